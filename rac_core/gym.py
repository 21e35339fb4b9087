"""Gymnasium environments over the MuJoCo tabletop tasks: rac's robots and tasks for any RL library.

Two ids, registered when this module is imported (and by :func:`register_envs`, idempotent):

- ``rac/Push-v0``: :class:`rac_core.sim.tasks.PushTask`, 2-D (dx, dy) actions, 10 steps;
- ``rac/PickPlace-v0``: :class:`rac_core.sim.tasks.PickPlaceTask`, 5-D (dx, dy, dz, dyaw, gripper)
  actions, 15 steps (three goals, five actions each).

Gymnasium 1.x has no plugin entry points; its ``"module:id"`` form imports the module first, so
nothing of rac needs importing by hand::

    env = gymnasium.make("rac_core.gym:rac/Push-v0", robot="so101")

Any installed robot kind works (``rac plugins`` lists them); pick-and-place refuses a robot without
a gripper at construction. Observations carry what rac's controllers see: every view's RGB, the
robot's pixels (known from its joints, the paper's point), the object-only goal image and the
normalised end-effector state. See docs/sim.md ("Gymnasium").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from rac_core.build import build_task, registered_spec
from rac_core.config import CameraConfig
from rac_core.experiments.transfer_config import ControlSettings, PickPlaceSettings
from rac_core.sim.env import EnvObservation, TabletopEnv
from rac_core.sim.scene import SceneConfig
from rac_core.sim.tasks import Task, TaskInstance

__all__ = ["ENV_IDS", "TabletopGymEnv", "register_envs"]

ObsDict = dict[str, np.ndarray]

ENV_IDS: dict[str, str] = {"push": "rac/Push-v0", "pick_place": "rac/PickPlace-v0"}
# rac's own action bounds per task kind (the transfer experiment's defaults), so policies act like its planners.
_ACTION_BOUNDS = {
    "push": (ControlSettings().action_low, ControlSettings().action_high),
    "pick_place": (PickPlaceSettings().action_low, PickPlaceSettings().action_high),
}
# Normalised end-effector position bounds: one workspace span beyond each side. Targets are clipped
# into the workspace, so the position stays within a few mm of [0, 1]; the bound only keeps the space finite.
_EE_LOW, _EE_HIGH = -1.0, 2.0
_MAX_INSTANCE = 2**31 - 1


class TabletopGymEnv(gymnasium.Env[ObsDict, np.ndarray]):
    """One rac robot on one tabletop task, as a Gymnasium environment (V views of H x W pixels).

    Observation (``spaces.Dict``):
        ``image``: [V, H, W, 3] uint8 RGB of every view (the first is the main view).
        ``robot_mask``: [V, H, W] int8 (MultiBinary), 1 on the robot's visible pixels.
        ``goal_image``: [V, H, W, 3] uint8 object-only image (robot hidden) of the current goal:
            push has one; pick-and-place has pick, lift and place, the one the next action works
            toward (``task.goal_index(steps taken)``).
        ``ee_state``: [5] float32 end-effector (x, y, z) normalised by the robot's workspace to [0, 1]
            (kept within [-1, 2]), yaw in radians, gripper command in [0, 1].

    Action: push ``[2]`` (dx, dy) metres; pick-and-place ``[5]`` (dx, dy, dz) metres, dyaw radians,
    gripper (0 open, 1 closed). Actions outside the action space are clipped into it (the end-effector
    target is then clipped to the workspace as in every rac episode); a wrong shape, a non-numeric or
    a non-finite action raises ValueError.

    Reward: minus the object's distance to its goal, metres (push: in the table plane; pick-and-place:
    3-D, to the place goal, whichever goal is current). ``terminated``: the task's success.
    ``truncated``: after the task's step count, by the TimeLimit wrapper of the registered ids
    (constructing this class directly has no limit). ``info``: ``distance``, ``success``,
    ``instance`` (the task instance's seed), ``goal_index``, ``actions_left`` (actions left for the
    current goal, the next one included: pick-and-place goals are due every 5 actions; None for a
    goal without a deadline, push).

    Args:
        robot: any installed robot kind (e.g. ``"franka"``, ``"so101"``).
        task: a task kind with action bounds here: ``"push"`` or ``"pick_place"`` (set by the registered id).
        render_mode: None or ``"rgb_array"`` (:meth:`render` gives the main view, [H, W, 3] uint8).
        width, height: image size of every view, pixels; default each camera's own (64 x 48).
        cameras: the views (default the scene's: the front view); e.g. ``[FRONT_VIEW, SIDE_VIEW]``
            from :mod:`rac_core.sim.scene` for the paper's two-view pick-and-place.
        variant: robot variant fields, e.g. ``{"colour": (0.2, 0.8, 0.2, 1.0)}`` (:class:`rac_core.robot.arm.VariantConfig`).

    Raises:
        UnknownKindError: no installed robot ``robot`` (the message lists the installed ones).
        GripperError: pick-and-place with a robot that cannot grasp.
        UnknownKindError: no installed task ``task``.
        ValueError: a task without action bounds here, an unknown ``render_mode``, or a bad image size (named).

    Attributes:
        sim: the wrapped :class:`rac_core.sim.env.TabletopEnv`.
        task: the rac task (:class:`rac_core.sim.tasks.Task`).
        instance: the current episode's task instance (None before the first reset).
        last_observation: the rac :class:`EnvObservation` of the latest reset or step, object poses
            included (for evaluation and scripted references such as :class:`rac_core.sim.scripted.ScriptedPush`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}  # one action is 0.2 s of simulated time

    def __init__(
        self,
        robot: str = "franka",
        task: str = "push",
        render_mode: Literal["rgb_array"] | None = None,
        width: int | None = None,
        height: int | None = None,
        cameras: Sequence[CameraConfig] | None = None,
        variant: dict[str, Any] | None = None,
    ) -> None:
        if task not in _ACTION_BOUNDS:
            raise ValueError(f"task must be one of {sorted(_ACTION_BOUNDS)} (the tasks with a Gymnasium action space), got {task!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.task_name = task
        views = [_sized(c, width, height) for c in (cameras if cameras is not None else SceneConfig().cameras)]
        spec, robot_variant = registered_spec(robot, variant)
        self.task: Task = build_task(task)
        self.task.check_robot(spec)  # before any MuJoCo work: refuse a robot the task cannot use
        self.sim = TabletopEnv(spec, self.task.scene(SceneConfig(cameras=views)), robot_variant)
        self.instance: TaskInstance | None = None
        self.last_observation: EnvObservation | None = None
        self._goal_images: np.ndarray | None = None  # [G, V, H, W, 3]
        self._steps = 0
        self._closed = False

        V, H, W = len(views), self.sim.height, self.sim.width
        low, high = _ACTION_BOUNDS[task]
        self.action_space = spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)
        ee_low = np.array([_EE_LOW] * 3 + [-math.pi, 0.0], dtype=np.float32)
        ee_high = np.array([_EE_HIGH] * 3 + [math.pi, 1.0], dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "image": spaces.Box(0, 255, (V, H, W, 3), dtype=np.uint8),
                "robot_mask": spaces.MultiBinary([V, H, W]),
                "goal_image": spaces.Box(0, 255, (V, H, W, 3), dtype=np.uint8),
                "ee_state": spaces.Box(ee_low, ee_high, dtype=np.float32),
            }
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[ObsDict, dict[str, Any]]:
        """Start an episode on a task instance.

        Args:
            seed: seeds :attr:`np_random` (Gymnasium semantics); the instance's seed is drawn from it.
            options: ``{"instance": k}`` runs rac's task instance ``k`` exactly (the one rac's own
                episodes with seed ``k`` use, :meth:`rac_core.sim.tasks.Task.instance`)
                without drawing from :attr:`np_random`.

        Raises:
            ValueError: an unknown option, or an instance that is not an int in [0, 2**31 - 1].
        """
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"instance"})
        if unknown:
            raise ValueError(f"options: unknown key(s) {unknown}; the only option is 'instance'")
        if "instance" in options:
            k = options["instance"]
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= _MAX_INSTANCE:
                raise ValueError(f"options['instance'] must be an int in [0, {_MAX_INSTANCE}], got {k!r}")
            instance_seed = int(k)
        else:
            instance_seed = int(self.np_random.integers(0, _MAX_INSTANCE, endpoint=True))
        self.instance = self.task.instance(instance_seed, self.sim.spec)
        self.last_observation = self.task.reset(self.sim, self.instance)
        goals = self.task.goals(self.sim, self.instance)
        self._goal_images = np.stack([g.images.numpy() for g in goals])
        self._steps = 0
        return self._obs(), self._info()

    def step(self, action: np.ndarray) -> tuple[ObsDict, float, bool, bool, dict[str, Any]]:
        """Execute one action (clipped into :attr:`action_space`); returns (obs, reward, terminated,
        truncated, info), ``truncated`` always False here (the registered TimeLimit sets it).

        Raises:
            RuntimeError: before the first :meth:`reset`.
            ValueError: the action has the wrong shape, is not numeric or not finite.
        """
        if self.instance is None:
            raise RuntimeError("call reset() before step()")
        shape = self.action_space.shape
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must be {shape[0]} numbers, got {action!r}") from exc
        if a.shape != shape or not np.isfinite(a).all():
            raise ValueError(f"action must be {shape[0]} finite numbers, got shape {list(a.shape)}: {a.tolist()}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        self.last_observation = self.sim.step(a)
        self._steps += 1
        info = self._info()
        return self._obs(), -info["distance"], info["success"], False, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The main view ``[H, W, 3]`` uint8 of the latest observation (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        if self.last_observation is None:
            raise RuntimeError("call reset() before render()")
        return self.last_observation.images[0].copy()

    def close(self) -> None:
        """Release the MuJoCo renderer; safe to call twice."""
        if not self._closed:
            self._closed = True
            self.sim.close()

    def _goal_index(self) -> int:
        return self.task.goal_index(self._steps)

    def _obs(self) -> ObsDict:
        """The observation dict of :attr:`last_observation`: fresh arrays, nothing shared with earlier ones."""
        o, goals = self.last_observation, self._goal_images
        assert o is not None and goals is not None
        ee = o.ee_state.astype(np.float32)  # a copy
        ee[:3] = np.clip(ee[:3], _EE_LOW, _EE_HIGH)
        return {
            "image": o.images.copy(),
            "robot_mask": o.masks.astype(np.int8),
            "goal_image": goals[self._goal_index()].copy(),
            "ee_state": ee,
        }

    def _info(self) -> dict[str, Any]:
        o, instance = self.last_observation, self.instance
        assert o is not None and instance is not None
        return {
            "distance": float(self.task.distance(o, instance)),
            "success": bool(self.task.success(o, instance)),
            "instance": int(instance.seed),
            "goal_index": self._goal_index(),
            "actions_left": self.task.actions_left(self._steps),
        }


def _sized(camera: CameraConfig, width: int | None, height: int | None) -> CameraConfig:
    """``camera`` at ``width`` x ``height`` (None: its own), validated (a bad size names the field)."""
    update = {k: v for k, v in (("width", width), ("height", height)) if v is not None}
    return CameraConfig.model_validate({**camera.model_dump(), **update}) if update else camera


def register_envs() -> None:
    """Register ``rac/Push-v0`` and ``rac/PickPlace-v0`` with Gymnasium (again: nothing happens).

    Each id's TimeLimit is its task's step count (push 10, pick-and-place 15).
    """
    for task, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=f"{__name__}:TabletopGymEnv",
                max_episode_steps=build_task(task).steps,
                kwargs={"task": task},
            )


register_envs()
