"""Scripted controllers that use the simulator's object poses: reference solutions of the tasks.

They check that a task is solvable with the robot's physics (the grasp holds, a straight push
reaches the goal) and give an upper reference for learned controllers. Both are closed-loop on
the observation and return the environment's actions.
"""

from __future__ import annotations

import math

import numpy as np

from rac_core.sim.env import EnvObservation, TabletopEnv
from rac_core.sim.tasks.pick_place import PickPlaceInstance, PickPlaceTask
from rac_core.sim.tasks.push import PushInstance

__all__ = ["ScriptedPickPlace", "ScriptedPush"]


class ScriptedPush:
    """Push the object straight from its start toward its goal.

    Every action moves the gripper along the start-goal line: by ``max_step`` until the object
    first moves, then by the object's remaining distance along the line plus any gap between
    gripper and object beyond the contact distance (the closest gripper-to-centre distance seen
    while pushing), at most ``max_step``; nothing once the object has reached the goal.

    Args:
        instance: the push task.
        max_step: longest displacement per action, metres.
    """

    def __init__(self, instance: PushInstance, max_step: float = 0.015) -> None:
        self.goal = np.asarray(instance.object_goal[:2], dtype=np.float64)
        line = self.goal - instance.object_start[:2]
        self.unit = line / max(float(np.linalg.norm(line)), 1e-12)
        self.max_step = max_step
        self._contact: float | None = None
        self._last: np.ndarray | None = None

    def action(self, observation: EnvObservation) -> np.ndarray:
        """(dx, dy) ``[2]`` for the next step."""
        obj = observation.object_poses[0, :2].astype(np.float64)
        along = float((obj - observation.ee_pose[:2]) @ self.unit)  # gripper behind the object's centre
        if self._last is not None and np.linalg.norm(obj - self._last) > 1e-3 and along > 0:
            self._contact = along if self._contact is None else min(self._contact, along)
        self._last = obj
        remaining = float((self.goal - obj) @ self.unit)
        if remaining <= 0:
            return np.zeros(2)
        advance = self.max_step if self._contact is None else remaining + max(0.0, along - self._contact)
        return min(self.max_step, advance) * self.unit


class ScriptedPickPlace:
    """Above the block, down, close, lift, over the place goal, down, open, up: one waypoint per
    action, timed to the task's three goals (waits fill each goal's remaining actions).

    Args:
        task: the task (its grasp measurement and goal poses are used).
        env: the environment it runs in.
        instance: the instance.
    """

    def __init__(self, task: PickPlaceTask, env: TabletopEnv, instance: PickPlaceInstance) -> None:
        grasp = task.grasp(env)
        c = task.config
        yaw = task.grip_yaw(instance.object_start[2])
        above = grasp.tool_xy(instance.object_start[:2], yaw, held=False)
        _, lift, place = task.goal_ee_poses(env, instance)
        down = np.array([*above, grasp.height, yaw])
        hover = down + [0.0, 0.0, c.hover_height, 0.0]
        carry = np.array([*place[:2], lift[2], yaw])
        release = place + [0.0, 0.0, 0.003, 0.0]  # just above the platform, so the block is set down
        # (end-effector target, gripper command) per goal, in order; the last waypoint repeats to the goal's end.
        self.plan = [
            [(hover, 0.0), (down, 0.0), (down, 1.0)],
            [(np.array([*down[:2], lift[2], yaw]), 1.0)],
            [(carry, 1.0), (release, 1.0), (release, 0.0), (place + [0.0, 0.0, 0.04, 0.0], 0.0)],
        ]
        self.steps_per_goal = c.steps_per_goal
        self.task = task

    def action(self, step: int, observation: EnvObservation) -> np.ndarray:
        """(dx, dy, dz, dyaw, gripper) ``[5]`` for action ``step`` (0-based)."""
        waypoints = self.plan[self.task.goal_index(step)]
        target, gripper = waypoints[min(step % self.steps_per_goal, len(waypoints) - 1)]
        delta = target - observation.ee_pose.astype(np.float64)
        delta[3] = (delta[3] + math.pi) % (2 * math.pi) - math.pi
        return np.array([*delta, gripper])
