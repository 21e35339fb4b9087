"""The Gymnasium environments (rac_core.gym) on real MuJoCo: API conformance, seeding, rac's instances,
truncation, success, and the errors of robots a task refuses."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.build import registered_spec  # noqa: E402
from rac_core.gym import ENV_IDS, TabletopGymEnv, register_envs  # noqa: E402
from rac_core.registry import UnknownKindError  # noqa: E402
from rac_core.sim.env import TabletopEnv  # noqa: E402
from rac_core.sim.grasp import GripperError  # noqa: E402
from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW  # noqa: E402
from rac_core.sim.scripted import ScriptedPush  # noqa: E402
from rac_core.sim.tasks import PickPlaceTask, PushTask  # noqa: E402

STEPS = {"push": 10, "pick_place": 15}


@pytest.fixture(scope="module")
def envs():
    """One Franka environment per task, made through the registered ids (TimeLimit included)."""
    made = {task: gym.make(env_id, robot="franka", render_mode="rgb_array") for task, env_id in ENV_IDS.items()}
    yield made
    for env in made.values():
        env.close()


@pytest.mark.parametrize("task", ["push", "pick_place"])
def test_check_env_passes_without_warnings(envs, task: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(envs[task].unwrapped)
    assert [str(w.message) for w in caught] == []


def test_spaces_are_rac_s(envs) -> None:
    push, pick = envs["push"], envs["pick_place"]
    assert push.action_space == gym.spaces.Box(-0.03, 0.03, (2,), np.float32)
    low, high = [-0.03, -0.03, -0.03, -0.4, 0.0], [0.03, 0.03, 0.03, 0.4, 1.0]
    assert pick.action_space == gym.spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)
    space = push.observation_space
    assert space["image"].shape == space["goal_image"].shape == (1, 48, 64, 3) and space["image"].dtype == np.uint8
    assert space["robot_mask"].shape == (1, 48, 64) and space["ee_state"].shape == (5,)
    obs, _ = push.reset(seed=0)
    assert obs["robot_mask"].any()  # the robot is in view, and its pixels are known
    assert np.array_equal(push.render(), obs["image"][0])


def test_make_by_module_id_in_a_fresh_process() -> None:
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'rac_core' not in sys.modules\n"
        "env = gym.make('rac_core.gym:rac/Push-v0', robot='so101')\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, reward, terminated, truncated, info = env.step(env.action_space.sample())\n"
        "assert obs['image'].shape == (1, 48, 64, 3) and reward == -info['distance']\n"
        "assert env.spec.max_episode_steps == 10 and gym.spec('rac/PickPlace-v0').max_episode_steps == 15\n"
        "env.close()\n"
        "print('ok', env.unwrapped.sim.spec.name)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["ok", "so101"]


def test_register_envs_is_idempotent() -> None:
    before = {env_id: gym.spec(env_id) for env_id in ENV_IDS.values()}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        register_envs()
        register_envs()
    assert caught == []
    assert {env_id: gym.spec(env_id) for env_id in ENV_IDS.values()} == before


def test_same_seed_same_observations(envs) -> None:
    actions = [np.array([0.02, -0.01], np.float32), np.array([-0.01, 0.03], np.float32)]

    def episode(env: gym.Env, seed: int) -> list:
        out = [env.reset(seed=seed)]
        out += [env.step(a) for a in actions]
        return out

    push = envs["push"]
    fresh = TabletopGymEnv(robot="franka", task="push")
    try:
        first, again, other = episode(push, 11), episode(fresh, 11), episode(push, 12)
    finally:
        fresh.close()
    for a, b in zip(first, again):
        assert data_equivalence(a, b, exact=True)
    assert first[0][1]["instance"] != other[0][1]["instance"]
    assert not np.array_equal(first[0][0]["goal_image"], other[0][0]["goal_image"])


def test_instance_option_is_rac_s_instance(envs) -> None:
    obs, info = envs["push"].reset(options={"instance": 7})
    assert info["instance"] == 7
    spec, variant = registered_spec("franka")
    task = PushTask()
    sim = TabletopEnv(spec, task.scene(), variant)
    try:
        instance = task.instance(7, spec)
        ref = task.reset(sim, instance)
        goal = task.goal(sim, instance).images.numpy()
    finally:
        sim.close()
    np.testing.assert_array_equal(envs["push"].unwrapped.last_observation.object_poses, ref.object_poses)
    np.testing.assert_array_equal(obs["image"], ref.images)
    np.testing.assert_array_equal(obs["goal_image"], goal)
    np.testing.assert_allclose(ref.object_poses[0, :2], instance.object_start[:2], atol=1e-3)

    _, info = envs["pick_place"].reset(options={"instance": 3})
    assert info["instance"] == 3
    np.testing.assert_array_equal(envs["pick_place"].unwrapped.instance.object_start, PickPlaceTask().sample(3).object_start)


@pytest.mark.parametrize("task", ["push", "pick_place"])
def test_truncated_at_the_task_s_step_count(envs, task: str) -> None:
    env = envs[task]
    unwrapped = env.unwrapped
    _, info = env.reset(seed=5)
    zero = np.zeros(env.action_space.shape, np.float32)  # nothing moves the object: never a success
    for step in range(1, STEPS[task] + 1):
        obs, reward, terminated, truncated, info = env.step(zero)
        assert (terminated, truncated) == (False, step == STEPS[task])
        assert reward == -info["distance"] and info["goal_index"] == unwrapped.task.goal_index(step)
        assert info["actions_left"] == (None if task == "push" else 5 - step % 5 if step < 10 else max(1, 15 - step))
        goals = unwrapped.task.goals(unwrapped.sim, unwrapped.instance)
        np.testing.assert_array_equal(obs["goal_image"], goals[info["goal_index"]].images.numpy())
    assert info["goal_index"] == (0 if task == "push" else 2)


def test_scripted_push_succeeds_and_terminates(envs) -> None:
    env = envs["push"]
    env.reset(options={"instance": 0})
    scripted = ScriptedPush(env.unwrapped.instance)
    for _ in range(STEPS["push"]):
        _, reward, terminated, truncated, info = env.step(scripted.action(env.unwrapped.last_observation))
        assert terminated == info["success"] and not truncated
        if terminated:
            break
    assert terminated and info["distance"] < PushTask().config.success_threshold and reward == -info["distance"]


def test_actions_are_clipped_and_nan_is_refused(envs) -> None:
    env = envs["push"].unwrapped  # no wrapper between the action and the environment
    env.reset(options={"instance": 2})
    clipped = env.step(np.array([0.03, -0.03], np.float32))[0]
    env.reset(options={"instance": 2})
    wild = env.step([1, -5.0])[0]  # a list of ints and floats, far out of the space
    assert data_equivalence(clipped, wild, exact=True)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"2 finite numbers, got shape \[5\]"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="numbers"):
        env.step(["a", "b"])


def test_bad_options_and_modes_are_refused(envs) -> None:
    env = envs["push"].unwrapped
    with pytest.raises(ValueError, match=r"options\['instance'\].*-1"):
        env.reset(options={"instance": -1})
    with pytest.raises(ValueError, match="unknown key.*'seed'"):
        env.reset(options={"seed": 3})
    with pytest.raises(ValueError, match="render_mode.*'human'"):
        TabletopGymEnv(render_mode="human")
    with pytest.raises(ValueError, match="task.*'stack'"):
        TabletopGymEnv(task="stack")  # type: ignore[arg-type]


def test_views_size_and_variant() -> None:
    green = (0.1, 0.9, 0.1, 1.0)
    env = TabletopGymEnv(robot="franka", width=32, height=24, cameras=[FRONT_VIEW, SIDE_VIEW], variant={"colour": green})
    try:
        obs, _ = env.reset(seed=0)
        assert obs["image"].shape == obs["goal_image"].shape == (2, 24, 32, 3) and obs["robot_mask"].shape == (2, 24, 32)
        assert obs in env.observation_space and env.render() is None
        robot = obs["image"][obs["robot_mask"].astype(bool)].astype(float)  # [P, 3] the robot's pixels
        assert len(robot) > 0 and robot[:, 1].mean() > 1.5 * max(robot[:, 0].mean(), robot[:, 2].mean())
    finally:
        env.close()
    with pytest.raises(ValueError, match="width"):
        TabletopGymEnv(width=0)


def test_unknown_robot_lists_the_installed_ones() -> None:
    with pytest.raises(UnknownKindError, match="unknown robot kind 'nope'; installed robot kinds: .*franka"):
        gym.make("rac/Push-v0", robot="nope")


def test_pick_place_refuses_a_robot_without_a_gripper() -> None:
    with pytest.raises(GripperError, match="robot 'ur5' has no gripper"):
        gym.make("rac/PickPlace-v0", robot="ur5")
