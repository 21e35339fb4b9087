"""rac_core.build with the installed plugins: a ready controller, and clear errors at build time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import rac_core
from rac_core.build import BuildError
from rac_core.config import ConfigError

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "push_franka.yaml"


def small(**overrides) -> dict:
    data = yaml.safe_load(CONFIG.read_text())
    data["planner"] = {"kind": "cem", "samples": 20, "elites": 4, "iterations": 2, "horizon": 2}
    data.update(overrides)
    return data


def test_build_from_yaml_dict_and_config_object() -> None:
    from_file = rac_core.build(CONFIG)
    assert isinstance(from_file, rac_core.Controller)
    assert from_file.robot.name == "franka" and from_file.planner.horizon == 5
    config = rac_core.load_config(small())
    assert rac_core.build(config).planner.horizon == 2
    assert rac_core.build(small()).bounds.dim == 2


def test_controller_plans_a_push_step_in_the_simulator() -> None:
    from rac_core.sim.env import TabletopEnv
    from rac_core.sim.tasks import PushTask

    controller = rac_core.build(small())
    env = TabletopEnv(controller.robot.spec)
    task = PushTask()
    instance = task.sample(0, controller.robot.spec.push_height)
    observation = task.reset(env, instance)
    step = controller.plan(observation.to_observation(), task.goal(env, instance))
    assert step.plan.shape == (2, 2) and step.evaluations == 40
    assert bool((step.action.abs() <= 0.03 + 1e-6).all())
    env.step(step.action.numpy())
    env.close()


def test_costs_see_the_observed_start_frame_and_its_robot_mask() -> None:
    from rac_core.images import to_model
    from rac_core.sim.env import TabletopEnv
    from rac_core.sim.tasks import PushTask

    controller = rac_core.build(small())
    seen = []

    def recording_cost(prediction, goal):
        seen.append(prediction)
        return prediction.images.mean(dim=(1, 2, 3, 4, 5))

    controller.cost = recording_cost
    env = TabletopEnv(controller.robot.spec)
    task = PushTask()
    instance = task.sample(0, controller.robot.spec.push_height)
    observation = task.reset(env, instance).to_observation()
    controller.plan(observation, task.goal(env, instance))
    env.close()
    prediction = seen[0]
    torch.testing.assert_close(prediction.start_images, to_model(observation.images))
    assert prediction.start_masks.dtype == torch.bool and prediction.start_masks.shape == (1, 48, 64)
    assert 0 < int(prediction.start_masks.sum()) < 48 * 64  # the robot is in view


def test_the_controller_remembers_the_world_around_the_robot_through_an_episode() -> None:
    from rac_core.sim.env import TabletopEnv
    from rac_core.sim.tasks import PushTask
    from rac_core.world_memory import WorldMemory

    controller = rac_core.build(small())
    seen = []
    predict = controller.world_model.predict

    def recording_predict(observation, actions, robot):
        seen.append(observation.world_memory)
        return predict(observation, actions, robot)

    controller.world_model.predict = recording_predict
    env = TabletopEnv(controller.robot.spec)
    task = PushTask()
    instance = task.sample(0, controller.robot.spec.push_height)
    goal = task.goal(env, instance)
    observations, masks = [], []
    observation = task.reset(env, instance).to_observation()
    for _ in range(2):
        step = controller.plan(observation, goal)
        state = observation.robot_state
        observations.append(observation.images)
        masks.append(controller.robot.masks(state.joint_positions[None], state.gripper.reshape(1), controller.cameras)[0])
        observation = env.step(step.action.numpy()).to_observation()
    env.close()
    expected = WorldMemory.from_frames(torch.stack(observations), torch.stack(masks))
    assert seen[-1] is controller.world_memory
    assert torch.equal(controller.world_memory.known, expected.known) and torch.equal(controller.world_memory.colours, expected.colours)
    assert int(seen[0].known.sum()) < int(seen[-1].known.sum()) < 48 * 64  # the arm moved; its base was never seen
    controller.reset()
    assert controller.world_memory is None


def test_a_binary_gripper_is_rounded_in_every_candidate_and_the_executed_action() -> None:
    from rac_core.sim.env import TabletopEnv
    from rac_core.sim.tasks import PickPlaceTask

    action = {"low": [-0.03, -0.03, -0.03, -0.4, 0.0], "high": [0.03, 0.03, 0.03, 0.4, 1.0], "binary_gripper": True}
    controller = rac_core.build(small(world_model={"kind": "static", "action_dim": 5}, action=action, cost={"kind": "ra", "ee_weight": 0.05}))
    grippers = []
    rollout = controller.robot.rollout

    def recording_rollout(state, actions, cameras):
        grippers.append(actions[..., 4])
        return rollout(state, actions, cameras)

    controller.robot.rollout = recording_rollout
    task = PickPlaceTask()
    env = TabletopEnv(controller.robot.spec, task.scene())
    instance = task.sample(0)
    observation = task.reset(env, instance).to_observation()
    step = controller.plan(observation, task.goals(env, instance)[0])
    env.close()
    seen = torch.cat([g.flatten() for g in grippers])
    assert set(seen.unique().tolist()) == {0.0, 1.0}
    assert set(step.plan[:, 4].tolist()) <= {0.0, 1.0}
    with pytest.raises(ConfigError, match="binary_gripper needs 5-D actions"):
        rac_core.build(small(action={"low": [-0.03, -0.03], "high": [0.03, 0.03], "binary_gripper": True}))


def test_gripper_at_deadline_changes_the_gripper_only_on_a_still_last_action_and_a_horizon_truncates_the_plan() -> None:
    from rac_core.sim.env import TabletopEnv
    from rac_core.sim.tasks import PickPlaceTask

    action = {"low": [-0.03, -0.03, -0.03, -0.4, 0.0], "high": [0.03, 0.03, 0.03, 0.4, 1.0], "binary_gripper": True, "gripper_at_deadline": True}
    planner = {"kind": "cem", "samples": 20, "elites": 4, "iterations": 2, "horizon": 5}
    controller = rac_core.build(
        small(world_model={"kind": "static", "action_dim": 5}, action=action, cost={"kind": "ra", "ee_weight": 0.05}, planner=planner)
    )
    seen = []
    rollout = controller.robot.rollout

    def recording_rollout(state, actions, cameras):
        seen.append(actions.clone())
        return rollout(state, actions, cameras)

    controller.robot.rollout = recording_rollout
    task = PickPlaceTask()
    env = TabletopEnv(controller.robot.spec, task.scene())
    instance = task.sample(0)
    observation = task.reset(env, instance).to_observation()  # gripper open
    goal = task.goals(env, instance)[0]  # closed
    env.close()
    step = controller.plan(observation, goal, horizon=3)
    assert {tuple(a.shape[1:]) for a in seen} == {(3, 5)}, "only the actions up to the goal's deadline are predicted"
    candidates = torch.cat(seen)
    assert set(candidates[:, :-1, 4].unique().tolist()) == {0.0}, "earlier actions keep the current (open) command"
    assert set(candidates[:, -1, 4].unique().tolist()) == {0.0, 1.0}, "the last one is planned"
    closing, staying = candidates[:, -1, 4] == 1.0, candidates[:, -1, 4] == 0.0
    assert torch.all(candidates[closing, -1, :4] == 0.0), "the hand holds still while the fingers close"
    assert torch.any(candidates[staying, -1, :4] != 0.0), "an action that keeps the gripper moves freely"
    assert step.plan.shape == (3, 5) and step.plan[-1, 4] == 1.0, "the goal's gripper (closed) is met at the deadline"
    assert step.action[4] == 0.0
    with pytest.raises(ValueError, match="horizon must be at least 1"):
        controller.plan(observation, goal, horizon=0)
    with pytest.raises(ConfigError, match="gripper_at_deadline needs 5-D actions"):
        rac_core.build(small(action={"low": [-0.03, -0.03], "high": [0.03, 0.03], "gripper_at_deadline": True}))


def test_world_model_action_dim_must_match_the_action_space() -> None:
    with pytest.raises(BuildError, match="takes 5-D actions but the action space has 2 dimensions"):
        rac_core.build(small(world_model={"kind": "static", "action_dim": 5}))


def test_camera_size_must_match_the_world_model() -> None:
    from rac_core.registry import ComponentConfig, Registration
    from rac_core.plugins import PluginHost
    from rac_core.world_models.static import StaticWorldModel

    class FixedSize(ComponentConfig):
        kind: str = "fixed_size"

    registry = PluginHost().load().registry
    registry.add(Registration("world_model", "fixed_size", FixedSize, lambda c, ctx: StaticWorldModel(2, (128, 96)), "x", "tests"))
    with pytest.raises(BuildError, match="predicts 128x96 images but the cameras are 64x48"):
        rac_core.build(small(world_model={"kind": "fixed_size"}), registry=registry)


def test_factory_failure_names_component_kind_and_plugin() -> None:
    with pytest.raises(BuildError, match=r"building robot 'franka' \(plugin 'franka'\) failed: .*no_such_link"):
        rac_core.build(small(robot={"kind": "franka", "variant": {"link_scale": {"no_such_link": 1.2}}}))


def test_invalid_planner_values_fail_validation() -> None:
    with pytest.raises(ConfigError, match="planner"):
        rac_core.build(small(planner={"kind": "cem", "samples": 5, "elites": 10}))


def test_goal_image_of_the_wrong_size_is_rejected() -> None:
    controller = rac_core.build(small())
    state = controller.robot.state_from_joints(controller.robot.kinematics.home.float(), torch.tensor(1.0))
    observation = rac_core.Observation(images=torch.zeros(1, 48, 64, 3, dtype=torch.uint8), robot_state=state)
    goal = rac_core.Goal(images=torch.from_numpy(np.zeros((1, 96, 128, 3), dtype=np.uint8)))
    with pytest.raises(ValueError, match=r"goal images have shape \(1, 96, 128, 3\), expected"):
        controller.plan(observation, goal)
