"""The ``simulator`` world model: ground-truth MuJoCo predictions, equal to stepping the environment."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

os.environ.setdefault("MUJOCO_GL", "egl")

import rac_core  # noqa: E402
from rac_core.build import (
    BuildError,  # noqa: E402
    build_task,  # noqa: E402
)
from rac_core.control.episodes import environment_for  # noqa: E402
from rac_core.images import to_uint8  # noqa: E402
from rac_core.protocols import WorldModel  # noqa: E402
from rac_core.sim.env import SimState  # noqa: E402
from rac_core.world_models.simulator import SimulatorWorldModel  # noqa: E402

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "push_franka.yaml"
B, T = 3, 3


def controller_config(**world_model) -> dict:
    data = yaml.safe_load(CONFIG.read_text())
    data["world_model"] = {"kind": "simulator", **world_model}
    data["planner"] = {"kind": "cem", "samples": 8, "elites": 2, "iterations": 1, "horizon": T}
    return data


@pytest.fixture(scope="module")
def setup():
    """A controller with the simulator world model, a second environment like the episode runner's,
    an observation of a push instance, candidates and their P_r rollout and prediction."""
    controller = rac_core.build(controller_config())
    task = build_task("push")
    env = environment_for(controller, task)
    instance = task.instance(3, controller.robot.spec)
    observation = task.reset(env, instance).to_observation()
    generator = torch.Generator().manual_seed(0)
    actions = (torch.rand(B, T, 2, generator=generator) - 0.5) * 0.06
    towards = instance.object_goal[:2] - instance.object_start[:2]
    actions[0] = torch.tensor(0.02 * towards / np.linalg.norm(towards), dtype=torch.float32)  # push the object
    robot = controller.robot.rollout(observation.robot_state, actions, controller.cameras)
    prediction = controller.world_model.predict(observation, actions, robot)
    yield controller, env, observation, actions, robot, prediction
    env.close()
    controller.close()


def test_builds_through_rac_core_build_and_is_a_world_model(setup) -> None:
    controller, *_ = setup
    model = controller.world_model
    assert isinstance(model, SimulatorWorldModel) and isinstance(model, WorldModel)
    assert model.action_dim == 2 and model.image_size == (64, 48)
    assert controller.config.world_model.kind == "simulator"


def test_prediction_shape_and_range(setup) -> None:
    *_, robot, prediction = setup
    assert prediction.images.shape == (B, T, 1, 3, 48, 64) and prediction.images.dtype == torch.float32
    assert 0.0 <= float(prediction.images.min()) and float(prediction.images.max()) <= 1.0
    assert prediction.robot is robot
    assert not torch.equal(prediction.images[0], prediction.images[1])  # candidates differ


def test_first_step_equals_stepping_the_environment(setup) -> None:
    """The action a controller executes is predicted exactly: stepping a second environment with the
    first candidate's first action from the same state renders the same image."""
    _, env, observation, actions, _, prediction = setup
    predicted = to_uint8(prediction.images).numpy()  # [B, T, V, H, W, 3]
    for b in range(B):
        env.set_state(observation.sim_state)
        stepped = env.step(actions[b, 0].numpy().astype(np.float64)).images
        differing = np.mean(np.any(stepped != predicted[b, 0], axis=-1))
        assert differing <= 0.001, (b, differing)


def test_sequence_equals_driving_the_environment_with_p_r_joints(setup) -> None:
    """Every predicted frame is what the environment renders when driven to P_r's joints."""
    _, env, observation, _, robot, prediction = setup
    predicted = to_uint8(prediction.images).numpy()
    for b in range(B):
        env.set_state(observation.sim_state)
        for t in range(T):
            env.gripper = float(robot.ee_state[b, t, 4])
            env.drive(robot.joint_positions[b, t].double().numpy())
            assert np.array_equal(env.observe().images, predicted[b, t]), (b, t)


def test_later_steps_stay_close_to_stepping_the_environment(setup) -> None:
    """``env.step`` re-targets from the pose the arm actually reached while P_r chains its targets, so
    later frames may differ by the arm's tracking error (a millimetre), never by more than a sliver."""
    _, env, observation, actions, _, prediction = setup
    predicted = to_uint8(prediction.images).numpy()
    env.set_state(observation.sim_state)
    for t in range(T):
        stepped = env.step(actions[0, t].numpy().astype(np.float64)).images
        assert np.mean(np.any(stepped != predicted[0, t], axis=-1)) < 0.15, t


def test_missing_sim_state_is_a_clear_error(setup) -> None:
    controller, _, observation, actions, robot, _ = setup
    with pytest.raises(ValueError, match=r"needs observations from rac's TabletopEnv \(Observation.sim_state\)"):
        controller.world_model.predict(replace(observation, sim_state=None), actions, robot)


def test_wrong_action_dim_is_a_clear_error(setup) -> None:
    controller, _, observation, _, robot, _ = setup
    with pytest.raises(ValueError, match=r"actions must be \[B, T, 2\]"):
        controller.world_model.predict(observation, torch.zeros(B, T, 5), robot)
    with pytest.raises(ValueError, match="covers"):
        controller.world_model.predict(observation, torch.zeros(B + 1, T, 2), robot)


def test_state_of_another_scene_is_refused(setup) -> None:
    controller, _, observation, actions, robot, _ = setup
    foreign = SimState(physics=observation.sim_state.physics[:-3], gripper=1.0)
    with pytest.raises(ValueError, match=r"does not fit the simulator world model's 'push' scene.*physics shape"):
        controller.world_model.predict(replace(observation, sim_state=foreign), actions, robot)


def test_builds_with_5d_actions_and_pick_place_scene() -> None:
    data = controller_config(action_dim=5, task="pick_place", threads=1)
    data["action"] = {"low": [-0.03, -0.03, -0.03, -0.5, 0.0], "high": [0.03, 0.03, 0.03, 0.5, 1.0]}
    controller = rac_core.build(data)
    task = build_task("pick_place")
    env = environment_for(controller, task)
    try:
        observation = task.reset(env, task.instance(0, controller.robot.spec)).to_observation()
        actions = torch.zeros(2, 2, 5)
        actions[:, :, 4] = 1.0
        robot = controller.robot.rollout(observation.robot_state, actions, controller.cameras)
        images = controller.world_model.predict(observation, actions, robot).images
        assert images.shape == (2, 2, 1, 3, 48, 64)
    finally:
        env.close()
        controller.close()


def test_bad_configs_fail_at_build_time() -> None:
    with pytest.raises(rac_core.ConfigError, match="world_model.task"):
        rac_core.build(controller_config(task="stack"))
    with pytest.raises(BuildError, match="takes 5-D actions"):
        rac_core.build(controller_config(action_dim=5))
    small = {"cameras": [{"name": "front", "width": 32, "height": 24}]}
    with pytest.raises(BuildError, match="the scene must be seen through the controller's cameras"):
        rac_core.build(controller_config(scene=small))


def test_without_camera_configs_the_scene_must_be_given(setup) -> None:
    from rac_core.build import build_component
    from rac_core.plugins import get_registry
    from rac_core.registry import BuildContext
    from rac_core.world_models.simulator import SimulatorWorldConfig

    controller, *_ = setup
    context = BuildContext(cameras=list(controller.cameras), robot=controller.robot)
    with pytest.raises(BuildError, match="give world_model.scene"):
        build_component("world_model", SimulatorWorldConfig(), context, get_registry())
    scene = {"cameras": [c.model_dump() for c in controller.config.cameras]}
    model = build_component("world_model", SimulatorWorldConfig(scene=scene), context, get_registry())
    assert model.image_size == (64, 48)
    model.close()


def test_controller_close_releases_the_simulator_and_may_be_repeated() -> None:
    controller = rac_core.build(controller_config())
    controller.close()
    controller.close()
