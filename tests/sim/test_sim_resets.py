"""Resets and collection starts place the robot clear of the objects, on every robot; instances do not
depend on the robot."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.sim.collection import RandomEpisodes  # noqa: E402
from rac_core.sim.env import TabletopEnv  # noqa: E402
from rac_core.sim.tasks import PickPlaceTask, PushTask  # noqa: E402

ROBOTS = ("so101", "franka", "ur5")  # the shipped robots (conftest builds their environments)
TOLERANCE = 1e-3  # metres an object may move while a reset settles (it sinks ~0.1 mm into the table)
SEEDS = range(20)


def moved(env: TabletopEnv, placed: np.ndarray, observed: np.ndarray) -> float:
    """How far (metres) object 0 ended from where it was placed, ``placed [3]`` (x, y, yaw) on the table."""
    z = env.scene.config.objects[0].half_height
    return float(np.linalg.norm(observed[0, :3] - np.array([placed[0], placed[1], z])))


def describe(displacements: dict[int, float]) -> str:
    return ", ".join(f"seed {s}: {d * 1000:.1f} mm" for s, d in displacements.items())


@pytest.mark.parametrize("robot", ROBOTS)
def test_push_resets_leave_the_object_where_it_was(make_env, robot: str) -> None:
    env, task = make_env(robot), PushTask()
    displacement = {}
    for seed in SEEDS:
        instance = task.sample(seed, env.spec.push_height)
        displacement[seed] = moved(env, instance.object_start, task.reset(env, instance).object_poses)
    bad = {s: d for s, d in displacement.items() if d > TOLERANCE}
    assert not bad, f"{robot}: push resets moved the object: {describe(bad)}"


@pytest.mark.parametrize("robot", ["so101", "franka"])  # the UR5 has no gripper: pick-and-place refuses it
def test_pick_place_resets_leave_the_block_where_it_was(make_env, robot: str) -> None:
    env, task = make_env(robot, "pick_place"), PickPlaceTask()
    displacement = {}
    for seed in range(5):
        instance = task.sample(seed)
        displacement[seed] = moved(env, instance.object_start, task.reset(env, instance).object_poses)
    bad = {s: d for s, d in displacement.items() if d > TOLERANCE}
    assert not bad, f"{robot}: pick-and-place resets moved the block: {describe(bad)}"


@pytest.mark.parametrize("robot", ROBOTS)
def test_random_episode_starts_leave_the_objects_where_they_were(make_env, robot: str) -> None:
    env = make_env(robot)
    episodes = RandomEpisodes(env.spec)
    displacement = {}
    for seed in SEEDS:
        objects, q = episodes.sample_start(env, np.random.default_rng(seed))
        displacement[seed] = moved(env, objects[0], env.reset(object_poses=objects, joints=q, gripper=1.0).object_poses)
    bad = {s: d for s, d in displacement.items() if d > TOLERANCE}
    assert not bad, f"{robot}: random-episode starts moved the object: {describe(bad)}"


def test_only_the_robot_start_depends_on_the_robot(make_env) -> None:
    task = PushTask()
    starts = {}
    for robot in ROBOTS:
        env = make_env(robot)
        instance = task.sample(3, env.spec.push_height)
        np.testing.assert_array_equal(instance.object_start, task.sample(3, 0.05).object_start)
        np.testing.assert_array_equal(instance.object_goal, task.sample(3, 0.05).object_goal)
        ee, _ = task.start(env, instance)
        observed = task.reset(env, instance)
        assert moved(env, instance.object_start, observed.object_poses) <= TOLERANCE
        np.testing.assert_allclose(observed.ee_pose[:3], ee[:3], atol=2e-3)  # the start used is the one reported
        starts[robot] = ee
    # the start only moves back against the push direction, never toward the object or up
    line = task.sample(3, 0.0).object_goal[:2] - task.sample(3, 0.0).object_start[:2]
    nominal = task.sample(3, 0.0).ee_start[:2]
    for robot, ee in starts.items():
        offset = ee[:2] - nominal
        assert float(offset @ line) <= 1e-3, f"{robot}: start moved toward the object by {offset.tolist()}"


def test_instances_are_the_ones_sampled_before() -> None:
    """The robots' starts changed, the instances' random stream did not: object start and goal of a
    seed are the ones the tasks always gave (values as first published, tolerance far above rounding)."""
    push = PushTask().sample(0, 0.015)
    np.testing.assert_allclose(push.object_start, [-0.0029690130361097727, 0.02375816659973406, -0.75943661421863], atol=1e-9)
    np.testing.assert_allclose(push.object_goal, [0.05505361835479928, 0.03903475805446292, -0.75943661421863], atol=1e-9)
    pick = PickPlaceTask().sample(7)
    np.testing.assert_allclose(pick.object_start, [0.007505727996280018, -0.03308358597091274, 0.21652303479353285], atol=1e-9)
    np.testing.assert_allclose(pick.object_place, [-0.016487568600564488, 0.04600332569822451, 0.21652303479353285], atol=1e-9)


def test_a_clear_start_is_kept_and_a_blocked_one_moves_just_clear(make_env) -> None:
    env = make_env("ur5")
    objects = np.array([[0.0, 0.0, 0.0]])
    far = np.array([-0.08, 0.0, env.spec.push_height, 0.0])
    ee, q = env.clear_start(far, np.array([-1.0, 0.0, 0.0]), objects, gripper=1.0)
    np.testing.assert_array_equal(ee, far)
    np.testing.assert_allclose(q, env.joints_for(far))
    on_top = np.array([-0.01, 0.0, env.spec.push_height, 0.0])
    assert env.clearance(env.joints_for(on_top), objects, 1.0) < 0  # the flange is inside the block
    ee, q = env.clear_start(on_top, np.array([-1.0, 0.0, 0.0]), objects, gripper=1.0)
    gap = env.clearance(q, objects, 1.0)
    assert 0.004 <= gap <= 0.01, f"clearance {gap * 1000:.1f} mm"
    assert ee[0] < on_top[0] and abs(ee[1]) < 1e-3 and abs(ee[2] - on_top[2]) < 1e-3
    with pytest.raises(ValueError, match="non-zero"):
        env.clear_start(on_top, np.zeros(3), objects, gripper=1.0)
