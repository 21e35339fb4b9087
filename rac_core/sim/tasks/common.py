"""What the tabletop tasks share: where objects not in the task wait, and goal images."""

from __future__ import annotations

import numpy as np
import torch

from rac_core.protocols import Goal
from rac_core.sim.env import TabletopEnv

__all__ = ["goal", "with_others_parked"]


def with_others_parked(env: TabletopEnv, first: np.ndarray) -> np.ndarray:
    """Object poses ``[N, 3]`` or ``[N, 7]`` (as ``first``): the task object first, any others parked on the
    table outside the workspace and the cameras' views of it."""
    first = np.asarray(first, dtype=np.float64)
    poses = [first]
    for i in range(1, len(env.scene.object_qpos)):
        x, y, z = 0.3, -0.3 + 0.12 * i, env.scene.config.objects[i].half_height
        poses.append(np.array([x, y, 0.0]) if first.shape[0] == 3 else np.array([x, y, z, 1.0, 0.0, 0.0, 0.0]))
    return np.stack(poses)


def goal(env: TabletopEnv, object_pose: np.ndarray, ee_pose: np.ndarray | None = None, gripper: float | None = None) -> Goal:
    """A goal with the object-only image(s) of the task object at ``object_pose`` ([3] on the table or
    [7]), and optionally the robot's goal end-effector pose [4] and gripper command."""
    images = env.render_world(with_others_parked(env, object_pose))
    ee = None if ee_pose is None else torch.as_tensor(np.asarray(ee_pose, dtype=np.float32))
    return Goal(images=torch.from_numpy(images), ee_pose=ee, gripper=gripper)
