"""The environment: deterministic episodes, exact state restore, the fast IK, control accuracy, clear errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from rac_core.build import registered_spec
from rac_core.robot.arm import ArmRobot
from rac_core.robot.ik import solve_ik
from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig
from rac_core.sim.ik import clip_target

OBJECT = np.array([[0.0, 0.0, 0.3]])


def start(env, xy=(-0.05, 0.0)):
    """Reset with the closed gripper at the push height, the object in the workspace centre."""
    ee = np.array([*xy, env.spec.push_height, 0.0])
    return env.reset(object_poses=OBJECT, joints=env.joints_for(ee), gripper=1.0)


@pytest.mark.parametrize("robot", ["so101", "franka"])
def test_same_seed_same_episode(robot: str) -> None:
    spec, variant = registered_spec(robot)
    policy = RandomPolicyConfig(length=6)
    a, b = RandomEpisodes(spec, policy=policy, variant=variant), RandomEpisodes(spec, policy=policy, variant=variant)
    first, again, other = a(7), b(7), a(8)
    for field in dataclasses.fields(first):
        x, y = getattr(first, field.name), getattr(again, field.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), field.name
        else:
            assert x == y, field.name
    assert not np.array_equal(first.images, other.images)
    assert first.masks.any(), "the robot is in view"


@pytest.mark.parametrize("robot", ["so101", "franka"])
def test_state_restore_reproduces_a_step_exactly(make_env, robot: str) -> None:
    env = make_env(robot)
    start(env)
    env.step(np.array([0.02, 0.0, 0.0, 0.0, 1.0]))
    state = env.get_state()
    action = np.array([0.03, 0.01, 0.01, 0.2, 0.5])
    first = env.step(action)
    env.step(np.array([-0.04, 0.02]))  # wander off
    env.set_state(state)
    again = env.step(action)
    for field in ("images", "masks", "ee_pose", "joints", "object_poses"):
        assert np.array_equal(getattr(first, field), getattr(again, field)), field
    assert first.gripper == again.gripper == 0.5


@pytest.mark.parametrize("robot", ["so101", "franka", "ur5"])
def test_fast_ik_matches_the_batched_solver(make_env, robot: str) -> None:
    env = make_env(robot)
    kin, spec = env.kinematics, env.spec
    rng = np.random.default_rng(3)
    low, high = np.array(spec.workspace.low), np.array(spec.workspace.high)
    q = env.joints_for(np.r_[(low + high) / 2, 0.0])
    for _ in range(40):
        action = np.r_[rng.normal(0.0, 0.035, 3), rng.normal(0.0, 0.3), 0.0]
        target = clip_target(spec, env.ik.ee_pose(q), action)
        ours, converged = env.ik.solve(target, q)
        theirs = solve_ik(kin, torch.from_numpy(target)[None], torch.from_numpy(q)[None])
        assert converged and bool(theirs.converged[0])
        np.testing.assert_allclose(ours, theirs.q[0].numpy(), atol=1e-6)
        np.testing.assert_allclose(env.ik.ee_pose(ours), kin.ee_xyzyaw(torch.from_numpy(ours)[None])[0].numpy(), atol=1e-12)
        q = ours


def test_targets_match_the_robot_model(make_env) -> None:
    env = make_env("franka")
    ee = np.array([0.08, -0.05, 0.02, 1.4])
    for action in (np.array([0.05, -0.1]), np.array([0.05, -0.1, -0.02, 0.4, 1.0])):
        expected = ArmRobot(env.spec).targets(torch.from_numpy(ee)[None], torch.from_numpy(action)[None])[0].numpy()
        np.testing.assert_allclose(clip_target(env.spec, ee, action), expected)


@pytest.mark.parametrize("robot", ["so101", "franka"])
def test_the_arm_reaches_its_target_within_a_step(make_env, robot: str) -> None:
    env = make_env(robot)
    start(env, xy=(0.0, 0.06))  # away from the object
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(25):
        q, _ = env.ik_target(np.r_[rng.normal(0.0, 0.03, 2), rng.normal(0.0, 0.01), 0.0, 1.0])
        env.drive(q)
        errors.append(np.linalg.norm(env.ee_pose()[:3] - env.ik.ee_pose(q)[:3]))
    assert np.median(errors) < 1.5e-3 and max(errors) < 1e-2


def test_observation(make_env) -> None:
    env = make_env("so101")
    obs = start(env)
    V, H, W = len(env.cameras), env.height, env.width
    assert obs.images.shape == (V, H, W, 3) and obs.images.dtype == np.uint8
    assert obs.masks.shape == (V, H, W) and obs.masks.dtype == bool and obs.masks.any()
    assert obs.depth is None and obs.joints.shape == (env.spec.dof,)
    expected = ArmRobot(env.spec).ee_state(torch.from_numpy(obs.ee_pose.astype(np.float64)), torch.tensor(1.0)).numpy()
    np.testing.assert_allclose(obs.ee_state, expected, atol=1e-6)
    np.testing.assert_allclose(obs.object_poses[0, :2], OBJECT[0, :2], atol=2e-3)
    state = obs.to_observation().robot_state
    assert state.joint_positions.shape == (env.spec.dof,) and float(state.gripper) == 1.0


def test_bad_input_is_named(make_env) -> None:
    env = make_env("franka")
    start(env)
    with pytest.raises(ValueError, match=r"2 \(dx, dy\) or 5.*shape \[3\]"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.01, np.nan]))
    before = env.get_state().physics
    with pytest.raises(ValueError, match=r"object poses must be \[1, 3\].*got shape \[2, 3\]"):
        env.reset(object_poses=np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"joints must be 7 finite values, got shape \[5\]"):
        env.reset(joints=np.zeros(5))
    np.testing.assert_array_equal(env.get_state().physics, before)  # a refused reset changes nothing
    with pytest.raises(ValueError, match=r"object poses must be \[1, 3\].*got shape \[1, 4\]"):
        env.set_object_poses(np.zeros((1, 4)))
    with pytest.raises(ValueError, match="object poses must be finite"):
        env.render_world(np.array([[0.0, np.inf, 0.0]]))
    with pytest.raises(ValueError, match=r"q_target must be 7 finite"):
        env.drive(np.zeros(6))
    with pytest.raises(ValueError, match="ee_pose must be 4 finite"):
        env.joints_for(np.zeros(3))
    with pytest.raises(ValueError, match="SimState of this environment"):
        env.set_state(make_env("so101").get_state())
    with pytest.raises(ValueError, match="action_seconds must be positive"):
        type(env)(env.spec, action_seconds=0.0)
