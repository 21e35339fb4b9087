"""push_other_agent: push's instances, a goal image with another agent in view, its pixels as the
goal's exclusion mask, and the robot-aware cost that ignores them (the paper's human-arm goals)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.build import build_component, build_task, registered_spec  # noqa: E402
from rac_core.images import to_model  # noqa: E402
from rac_core.plugins import get_registry  # noqa: E402
from rac_core.protocols import Prediction, RobotRollout  # noqa: E402
from rac_core.registry import BuildContext  # noqa: E402
from rac_core.sim.env import TabletopEnv  # noqa: E402
from rac_core.sim.other_agent import capsule_arm, footprint_distance  # noqa: E402
from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW, SceneConfig  # noqa: E402
from rac_core.sim.tasks import PushOtherAgentTask, PushOtherAgentTaskConfig, PushTask  # noqa: E402
from rac_core.sim.tasks.common import with_others_parked  # noqa: E402

SEEDS = range(10)


@pytest.fixture(scope="module")
def two_views() -> Iterator[TabletopEnv]:
    """The Franka seen by the main and the side camera (every camera gets a mask)."""
    spec, variant = registered_spec("franka")
    env = TabletopEnv(spec, SceneConfig(cameras=[FRONT_VIEW, SIDE_VIEW]), variant)
    yield env
    env.close()


def object_pixels(env: TabletopEnv, object_pose: np.ndarray) -> np.ndarray:
    """[V, H, W] bool: the pixels the object at ``object_pose`` changes in the robot-free render."""
    here = env.render_world(with_others_parked(env, object_pose))
    away = env.render_world(with_others_parked(env, np.array([0.3, 0.4, 0.0])))  # off the table's visible part
    return (here != away).any(axis=-1)


def test_it_is_a_registered_task_with_2d_actions() -> None:
    task = build_task("push_other_agent")
    assert isinstance(task, PushOtherAgentTask) and task.name == "push_other_agent" and task.action_dim == 2
    assert get_registry().get("task", "push_other_agent").description
    off = build_task({"kind": "push_other_agent", "exclusion_mask": False, "agent_rgba": [0.1, 0.1, 0.1, 1.0], "standoff": 0.08})
    assert not off.config.exclusion_mask and off.config.standoff == 0.08
    with pytest.raises(Exception, match="standoff"):
        build_task({"kind": "push_other_agent", "standoff": 0.01})  # the hand would lie on the goal
    with pytest.raises(Exception, match="agent"):
        build_task({"kind": "push_other_agent", "agent": "robot_arm"})


@pytest.mark.parametrize("robot", ["franka", "so101"])
def test_same_seeds_give_push_instances(robot: str) -> None:
    spec, _ = registered_spec(robot)
    push, other = PushTask(), PushOtherAgentTask()
    fingertips = []
    for seed in SEEDS:
        a, b = push.instance(seed, spec), other.instance(seed, spec)
        assert a.seed == b.seed == seed
        for field in ("object_start", "object_goal", "ee_start"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), (seed, field)
        assert other.instance(seed, spec).agent.fingertips.tolist() == b.agent.fingertips.tolist()  # deterministic
        fingertips.append(b.agent.fingertips[:2] - b.object_goal[:2])
    # several distinct poses: the hand approaches the goal from both sides of the view, from many directions
    angles = np.degrees(np.arctan2(*np.array(fingertips).T[::-1]))
    assert len(np.unique(np.round(angles))) == len(SEEDS)
    assert (angles > 0).any() and (angles < 0).any()


def test_the_agent_is_in_the_goal_image_only(two_views: TabletopEnv) -> None:
    env, push, other = two_views, PushTask(), PushOtherAgentTask()
    ngeom = env.model.ngeom
    for seed in (0, 1, 2):
        clean_instance, instance = push.instance(seed, env.spec), other.instance(seed, env.spec)
        first = push.reset(env, clean_instance)
        after_push = env.step(np.array([0.01, 0.0]))
        obs = other.reset(env, instance)
        state = env.get_state().physics.copy()
        goal = other.goal(env, instance)
        # drawing the goal changed nothing the episode sees: no geom, no state; the episode is push's, bit for bit
        assert env.model.ngeom == ngeom and np.array_equal(env.get_state().physics, state)
        assert np.array_equal(obs.images, first.images) and np.array_equal(obs.masks, first.masks)
        assert np.array_equal(env.step(np.array([0.01, 0.0])).images, after_push.images)

        clean = push.goal(env, clean_instance).images.numpy()
        images, mask = goal.images.numpy(), goal.exclusion_mask.numpy()
        assert goal.ee_pose is None and goal.gripper is None  # as push's goal
        assert mask.shape == images.shape[:3] == (2, env.height, env.width) and mask.dtype == bool
        assert mask.any(axis=(1, 2)).all(), "the agent is in view of both cameras"
        changed = (images != clean).any(axis=-1)
        # A pixel is the agent's when any of its supersamples shows it, so every pixel the agent
        # blends into is in the mask: outside it the image is push's goal exactly (measured: 0 of
        # about 6000 pixels differ), and within it nearly every pixel differs (measured: all).
        assert not (changed & ~mask).any(), f"seed {seed}: {int((changed & ~mask).sum())} pixels outside the mask differ"
        assert changed[mask].mean() > 0.95


def test_the_mask_is_in_the_main_view_and_clear_of_the_goal(make_env) -> None:
    env, task = make_env("franka"), PushOtherAgentTask()
    for seed in SEEDS:
        instance = task.instance(seed, env.spec)
        task.reset(env, instance)
        mask = task.goal(env, instance).exclusion_mask.numpy()[0]
        assert 0.02 < mask.mean() < 0.25, f"seed {seed}: the agent covers {mask.mean():.1%} of the main view"
        border = np.concatenate([mask[0], mask[-1], mask[:, 0], mask[:, -1]])
        assert border.any(), f"seed {seed}: the arm must enter from the image border"
        goal_object = object_pixels(env, instance.object_goal)[0]
        assert goal_object.any() and not (mask & goal_object).any(), f"seed {seed}: the agent hides the object at its goal"
        (u, v), _ = env.cameras[0].project(np.array([*instance.object_goal[:2], 0.02]))
        assert not mask[round(float(v)), round(float(u))]
        gap = min(footprint_distance(instance.object_goal[:2], c) for c in capsule_arm(instance.agent))
        assert gap == pytest.approx(task.config.standoff, abs=1e-5)


def test_exclusion_mask_false_keeps_the_image_and_drops_the_mask(make_env) -> None:
    env = make_env("franka")
    masked, unmasked = PushOtherAgentTask(), PushOtherAgentTask(PushOtherAgentTaskConfig(exclusion_mask=False))
    instance = masked.instance(3, env.spec)
    masked.reset(env, instance)
    with_mask, without = masked.goal(env, instance), unmasked.goal(env, unmasked.instance(3, env.spec))
    assert without.exclusion_mask is None and with_mask.exclusion_mask is not None
    assert torch.equal(with_mask.images, without.images)
    with pytest.raises(TypeError, match="its own instances"):
        masked.goal(env, PushTask().instance(3, env.spec))


def _cost(kind: str):
    registry = get_registry()
    return build_component("cost", registry.config("cost", kind), BuildContext(registry=registry), registry)


def _still(images: torch.Tensor) -> Prediction:
    """A one-candidate, one-step prediction showing ``images [V, H, W, 3]`` uint8, no robot in view."""
    V, H, W, _ = images.shape
    rollout = RobotRollout(
        ee_pose=torch.zeros(1, 1, 4), ee_state=torch.zeros(1, 1, 5), joint_positions=torch.zeros(1, 1, 7),
        masks=torch.zeros(1, 1, V, H, W, dtype=torch.bool), reachable=torch.ones(1, 1, dtype=torch.bool),
    )
    return Prediction(images=to_model(images)[None, None], robot=rollout)


def test_the_ra_cost_ignores_the_agent_where_the_pixel_cost_cannot(make_env) -> None:
    env, push = make_env("franka"), PushTask()
    masked, unmasked = PushOtherAgentTask(), PushOtherAgentTask(PushOtherAgentTaskConfig(exclusion_mask=False))
    ra, pixel = _cost("ra"), _cost("pixel")
    for seed in (0, 5):
        instance = masked.instance(seed, env.spec)
        masked.reset(env, instance)
        clean = push.goal(env, push.instance(seed, env.spec))
        agent, agent_unmasked = masked.goal(env, instance), unmasked.goal(env, instance)
        reached = _still(clean.images)  # the object exactly at its goal, as push's goal image shows it
        ra_rise = float(ra(reached, agent) - ra(reached, clean))
        pixel_rise = float(pixel(reached, agent) - pixel(reached, clean))
        assert float(ra(reached, clean)) == 0.0 and ra_rise == 0.0  # invariant to the agent: its pixels are masked
        assert pixel_rise > 1e-3 and ra_rise < pixel_rise
        assert float(ra(reached, agent_unmasked)) > 1e-3  # without the mask the ra cost sees the agent too
