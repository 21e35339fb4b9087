"""A :class:`~rac_core.hardware.driver.RobotDriver` over rac's MuJoCo tabletop: the simulator standing
in for a robot.

It sets up one task instance (the same instance ``i`` that ``rac control`` runs as episode ``i``),
then executes commands with :meth:`rac_core.sim.env.TabletopEnv.step`: IK to joint targets, joint
position control for one action's duration. Simulated time only passes inside :meth:`command`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from rac_core.build import build_task, registered_spec  # noqa: E402
from rac_core.camera import Camera  # noqa: E402
from rac_core.config import CameraConfig  # noqa: E402
from rac_core.hardware.driver import DriverObservation, StopOnExit  # noqa: E402
from rac_core.protocols import Goal  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.sim.env import EnvObservation, TabletopEnv  # noqa: E402
from rac_core.sim.scene import FRONT_VIEW, SceneConfig  # noqa: E402
from rac_core.validation import SEED_MAX  # noqa: E402

__all__ = ["SimulatedDriver"]


class SimulatedDriver(StopOnExit):
    """A robot in the MuJoCo tabletop, at the start of a task instance.

    Args:
        robot: robot kind (see ``rac plugins``).
        task: ``push`` or ``pick_place``.
        instance: task instance (its seed), 0 to 2**32 - 1.
        cameras: the views to render (default: the scene's front view, 64 x 48); pass the
            controller's ``config.cameras`` so images match what it plans with.

    Attributes:
        spec: the robot.
        cameras: the calibration of each view, in image order.
        env: the simulation (read object poses from it in tests; commanding it directly bypasses
            the driver).
        task: the task; ``instance`` its instance.
        stops: how many times :meth:`stop` was called.

    Raises:
        UnknownKindError: no such robot (the installed ones are listed).
        UnknownKindError: no such task.
        ValueError: a task the robot cannot do, or a bad instance.
    """

    def __init__(
        self,
        robot: str = "franka",
        task: str = "push",
        instance: int = 0,
        cameras: list[CameraConfig] | None = None,
    ) -> None:
        if isinstance(instance, bool) or not isinstance(instance, (int, np.integer)) or not 0 <= instance <= SEED_MAX:
            raise ValueError(f"instance must be an integer from 0 to {SEED_MAX}, got {instance!r}")
        self.task = build_task(task)
        spec, variant = registered_spec(robot)
        self.task.check_robot(spec)
        views = list(cameras) if cameras is not None else [FRONT_VIEW]
        self.env = TabletopEnv(spec, self.task.scene(SceneConfig(cameras=views)), variant)
        self.spec: RobotSpec = spec
        self.cameras: list[Camera] = list(self.env.cameras)
        self.instance = self.task.instance(int(instance), spec)
        self.stops = 0
        self._closed = False
        try:
            self._last: EnvObservation = self.task.reset(self.env, self.instance)
            self._goals: list[Goal] = self.task.goals(self.env, self.instance)
        except BaseException:
            self.env.close()
            raise

    def observe(self) -> DriverObservation:
        """The cameras and the arm after the last command (or the reset); timestamp: simulated seconds."""
        self._check_open()
        last = self._last
        return DriverObservation(
            images=last.images,
            joints=last.joints.astype(np.float64),
            gripper=float(last.gripper),
            ee_pose=last.ee_pose.astype(np.float64),
            timestamp=float(self.env.data.time),
        )

    def command(self, action: np.ndarray) -> None:
        """One action (2 or 5 values) for ``action_seconds`` of simulated time.

        Raises:
            ValueError: not 2 or 5 finite values (the environment's check, naming them).
            RuntimeError: the driver is closed.
        """
        self._check_open()
        self._last = self.env.step(np.asarray(action, dtype=np.float64))

    def stop(self) -> None:
        """Hold the arm where it is: its position actuators aim at the current joints. Nothing moves
        between commands anyway (simulated time stands still), so this is all a stop needs; a no-op
        after :meth:`close`."""
        self.stops += 1
        if self._closed:
            return
        robot, data = self.env.scene.robot, self.env.data
        data.ctrl[robot.arm_actuators] = data.qpos[robot.arm_qpos]

    def close(self) -> None:
        """Release the renderer; idempotent."""
        if not self._closed:
            self._closed = True
            self.env.close()

    # ------------------------------------------------------------------ what only a simulation has
    def goals(self) -> list[Goal]:
        """The task's goals in order (push: one; pick-and-place: pick, lift, place): object-only
        images through the driver's cameras, with goal end-effector poses where the task has them."""
        return list(self._goals)

    def goal(self) -> Goal:
        """The task's final goal: the object-only image of the objects where they should end up."""
        return self._goals[-1]

    def distance(self) -> float:
        """The task's object-to-goal distance now, metres."""
        return float(self.task.distance(self._last, self.instance))

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"SimulatedDriver({self.spec.name!r}) is closed")
