"""Push and pick-and-place: scripted solutions succeed, doing nothing fails, goal images are robot-free."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from rac_core.sim.scene import ROBOT_GROUP  # noqa: E402
from rac_core.sim.scripted import ScriptedPickPlace, ScriptedPush  # noqa: E402
from rac_core.sim.tasks import GOALS, PickPlaceTask, PushTask  # noqa: E402


def pixel(env, position: np.ndarray) -> tuple[int, int]:
    """(row, column) of a world point in the first view."""
    uv, _ = env.cameras[0].project(np.asarray(position, dtype=np.float64)[None])
    return round(float(uv[0, 1])), round(float(uv[0, 0]))


def dilate(masks: np.ndarray) -> np.ndarray:
    """[V, H, W] masks grown by one pixel (4-neighbourhood)."""
    padded = np.pad(masks, ((0, 0), (1, 1), (1, 1)))
    return masks | padded[:, :-2, 1:-1] | padded[:, 2:, 1:-1] | padded[:, 1:-1, :-2] | padded[:, 1:-1, 2:]


def assert_no_robot_in_goal_renders(env) -> None:
    """MuJoCo's segmentation of the goal-image view (robot group hidden) holds no robot geom."""
    renderer = mujoco.Renderer(env.model, env.height, env.width)
    option = mujoco.MjvOption()
    option.geomgroup[ROBOT_GROUP] = 0
    renderer.enable_segmentation_rendering()
    mujoco.mj_forward(env.model, env.data)
    for camera in env.cameras:
        renderer.update_scene(env.data, camera.name, scene_option=option)
        ids = renderer.render()[..., 0]
        assert not np.isin(ids, env.scene.robot.geoms).any()
    renderer.close()


@pytest.mark.parametrize("robot", ["franka", "so101"])
def test_straight_push_succeeds_and_no_push_fails(make_env, robot: str) -> None:
    env, task = make_env(robot), PushTask()
    for seed in (0, 1):
        instance = task.sample(seed, env.spec.push_height)
        obs = task.reset(env, instance)
        assert not task.success(obs, instance)
        controller = ScriptedPush(instance)
        for _ in range(task.config.steps):
            obs = env.step(controller.action(obs))
        assert task.success(obs, instance), f"seed {seed}: {task.distance(obs, instance):.3f} m from the goal"
        obs = task.reset(env, instance)
        for _ in range(task.config.steps):
            obs = env.step(np.zeros(2))
        assert not task.success(obs, instance)
        assert task.distance(obs, instance) == pytest.approx(task.config.goal_distance, abs=0.005)


def test_push_goal_image_is_robot_free_and_shows_the_moved_object(make_env) -> None:
    env, task = make_env("franka"), PushTask()
    instance = task.sample(3, env.spec.push_height)
    obs = task.reset(env, instance)
    state = env.get_state()
    goal = task.goal(env, instance).images.numpy()
    here = env.render_world()
    np.testing.assert_array_equal(env.get_state().physics, state.physics)  # rendering moved nothing
    assert obs.masks.any()
    away = ~dilate(obs.masks)  # supersampled edge pixels blend robot and background
    np.testing.assert_array_equal(here[away], obs.images[away])  # only the robot's pixels change
    assert (here[obs.masks] != obs.images[obs.masks]).any(axis=-1).mean() > 0.9
    assert_no_robot_in_goal_renders(env)
    for position in (instance.object_start, instance.object_goal):  # the object left here and arrived there
        r, c = pixel(env, [position[0], position[1], 0.02])
        assert np.abs(goal[0, r, c].astype(int) - here[0, r, c].astype(int)).sum() > 60


def test_pick_place_goals(make_env) -> None:
    env, task = make_env("franka", "pick_place"), PickPlaceTask()
    instance = task.sample(0)
    task.reset(env, instance)
    goals = task.goals(env, instance)
    assert len(goals) == len(GOALS) == 3
    start = env.render_world()
    np.testing.assert_array_equal(goals[0].images.numpy(), start)  # picking moves nothing yet
    poses = task.goal_object_poses(instance)
    for g, pose in zip(goals[1:], poses[1:]):
        image = g.images.numpy()
        r, c = pixel(env, pose[:3])
        assert np.abs(image[0, r, c].astype(int) - start[0, r, c].astype(int)).sum() > 60
        assert g.ee_pose.shape == (4,)
    assert poses[1, 2] - poses[0, 2] == pytest.approx(task.config.lift_height)
    assert poses[2, 2] == pytest.approx(2 * task.config.platform.size[2] + task.config.block.half_height)
    ee = task.goal_ee_poses(env, instance)
    np.testing.assert_allclose(ee[1] - ee[0], [0.0, 0.0, task.config.lift_height, 0.0])
    assert [task.goal_index(t) for t in (0, 4, 5, 9, 10, 14, 20)] == [0, 0, 1, 1, 2, 2, 2]
    assert [task.actions_left(t) for t in (0, 4, 5, 9, 10, 14, 20)] == [5, 1, 5, 1, 5, 1, 1]
    assert [g.gripper for g in goals] == [1.0, 1.0, 0.0], "closed on the block, held, released"
    assert env.scene.config.grip_force == task.config.grip_force
    assert task.config.steps == 15
    assert_no_robot_in_goal_renders(env)


@pytest.mark.parametrize("robot", ["franka", "so101"])
def test_scripted_pick_and_place_succeeds(make_env, robot: str) -> None:
    env, task = make_env(robot, "pick_place"), PickPlaceTask()
    for seed in (0, 1):
        instance = task.sample(seed)
        obs = task.reset(env, instance)
        assert not task.success(obs, instance)
        controller = ScriptedPickPlace(task, env, instance)
        heights = []
        for t in range(task.config.steps):
            obs = env.step(controller.action(t, obs))
            heights.append(obs.object_poses[0, 2])
        assert max(heights) > task.config.block.half_height + 0.06, "the block was lifted"
        assert task.success(obs, instance), f"seed {seed}: {task.distance(obs, instance):.3f} m from the goal"


@pytest.mark.parametrize("robot", ["franka", "so101"])
def test_a_grasp_a_few_millimetres_off_still_lifts_the_block(make_env, robot: str) -> None:
    """A planner puts the hand within millimetres of the grasp pose, not on it: at the task's grip
    force the fingers still hold the block when they close off-centre across or above it."""
    env, task = make_env(robot, "pick_place"), PickPlaceTask()
    instance = task.sample(0)
    pick = task.goal_ee_poses(env, instance)[0]

    def go(target: np.ndarray, gripper: float, obs):
        delta = target - obs.ee_pose
        delta[3] = (delta[3] + np.pi) % (2 * np.pi) - np.pi
        return env.step(np.array([*delta, gripper]))

    for offset in ([0.0, 0.005, 0.0], [0.0, -0.005, 0.0], [0.0, 0.0, 0.005]):
        obs = task.reset(env, instance)
        start_height = obs.object_poses[0, 2]
        grasp = pick + np.array([*offset, 0.0])
        obs = go(grasp + [0.0, 0.0, 0.03, 0.0], 0.0, obs)
        obs = go(grasp, 0.0, obs)
        obs = go(grasp, 1.0, obs)
        for _ in range(3):
            obs = go(obs.ee_pose + [0.0, 0.0, 0.03, 0.0], 1.0, obs)
        assert obs.object_poses[0, 2] - start_height > 0.05, f"{robot}: the block slipped out with the hand {offset} m off"


def test_pick_place_needs_its_scene(make_env) -> None:
    with pytest.raises(ValueError, match="scene is not this task's"):
        PickPlaceTask().reset(make_env("franka"), PickPlaceTask().sample(0))
