"""simulate(): candidate joint-target sequences from one state, equal to stepping the environment."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rac_core.protocols import RobotState
from rac_core.robot.arm import ArmRobot

T = 3


def planned(env, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint targets [B, T, J] and gripper commands [B, T] that P_r gives for ``actions [B, T, 5]``."""
    obs = env.observe()
    state = RobotState(
        joint_positions=torch.from_numpy(obs.joints.astype(np.float64)),
        ee_pose=torch.from_numpy(obs.ee_pose.astype(np.float64)),
        gripper=torch.tensor(obs.gripper, dtype=torch.float64),
    )
    rollout = ArmRobot(env.spec).rollout(state, torch.from_numpy(actions), env.cameras)
    return rollout.joint_positions.numpy(), rollout.ee_state[..., 4].numpy()


@pytest.fixture(params=["so101", "franka"])
def setup(request, make_env):
    env = make_env(request.param)
    ee = np.array([-0.055, 0.0, env.spec.push_height, 0.0])
    env.reset(object_poses=np.array([[0.0, 0.0, 0.4]]), joints=env.joints_for(ee), gripper=1.0)
    rng = np.random.default_rng(1)
    actions = np.zeros((3, T, 5))
    actions[:, :, 0] = 0.02  # push toward the object
    actions[:, :, 1:4] = rng.normal(0.0, [0.01, 0.005, 0.1], size=(3, T, 3))
    actions[:, :, 4] = rng.uniform(0.6, 1.0, size=(3, T))
    actions[2] = actions[0]  # a repeated candidate
    joints, gripper = planned(env, actions)
    return env, joints, gripper


def test_simulate_equals_stepping_the_environment(setup) -> None:
    env, joints, gripper = setup
    state = env.get_state()
    result = env.simulate(state, joints, gripper, render="all")
    V, H, W = len(env.cameras), env.height, env.width
    assert result.images.shape == (3, T, V, H, W, 3) and result.images.dtype == np.uint8
    assert result.object_poses.shape == (3, T, 1, 7) and result.joints.shape == (3, T, env.spec.dof)
    np.testing.assert_array_equal(env.get_state().physics, state.physics)  # the environment did not move
    for b in (0, 1):
        env.set_state(state)
        for t in range(T):
            env.gripper = float(gripper[b, t])
            env.drive(joints[b, t])
            obs = env.observe()
            assert np.array_equal(result.images[b, t], obs.images), (b, t)
            assert np.array_equal(result.object_poses[b, t], env.object_poses()), (b, t)
            assert np.array_equal(result.joints[b, t], env.joints()), (b, t)
    assert np.array_equal(result.images[2], result.images[0])
    moved = np.linalg.norm(result.object_poses[:, -1, 0, :2] - result.object_poses[:, 0, 0, :2], axis=-1)
    assert moved.max() > 0.005  # the candidates pushed the object


def test_render_last_and_threads_give_the_same_outcomes(setup) -> None:
    env, joints, gripper = setup
    state = env.get_state()
    every = env.simulate(state, joints, gripper, render="all")
    last = env.simulate(state, joints, gripper, render="last")
    assert last.images.shape[1] == 1
    np.testing.assert_array_equal(last.images[:, 0], every.images[:, -1])
    threads = env.threads
    try:
        env.threads = 1
        single = env.simulate(state, joints, gripper)
    finally:
        env.threads = threads
    np.testing.assert_array_equal(single.images, last.images)
    np.testing.assert_array_equal(single.object_poses, last.object_poses)


def test_simulate_rejects_bad_input(make_env) -> None:
    env = make_env("franka")
    env.reset()
    state = env.get_state()
    J = env.spec.dof
    good_q, good_g = np.zeros((2, 3, J)) + np.asarray(env.spec.home), np.ones((2, 3))
    with pytest.raises(ValueError, match=rf"joint_targets must be \[B, T, {J}\].*\[2, 3, 6\]"):
        env.simulate(state, np.zeros((2, 3, 6)), good_g)
    with pytest.raises(ValueError, match=r"gripper must be \[B, T\] = \[2, 3\].*\[2\]"):
        env.simulate(state, good_q, np.ones(2))
    bad = good_q.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"joint_targets contains NaN or inf at \[b, t\] = \[\[1, 2\]\]"):
        env.simulate(state, bad, good_g)
    with pytest.raises(ValueError, match="render must be 'last' or 'all'"):
        env.simulate(state, good_q, good_g, render="first")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="SimState of this environment"):
        env.simulate(object(), good_q, good_g)  # type: ignore[arg-type]
