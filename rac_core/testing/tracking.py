"""How closely a robot's simulated arm reaches the end-effector targets its actions command.

Every action is an end-effector displacement: :meth:`rac_core.sim.env.TabletopEnv.step` turns it into
joint targets by IK and servos the arm there for one action's duration. If the arm does not get
there (stiff joint friction, heavy damping, weak gains), P_r's prediction of where the gripper is,
and so the robot masks the world model is given, drift from what the camera sees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rac_core.robot.spec import RobotSpec
from rac_core.robot.variants import RobotVariant

__all__ = ["TrackingErrors", "tracking_errors"]


@dataclass(frozen=True)
class TrackingErrors:
    """Per-action misses of a random action sequence.

    Attributes:
        position_mm: [N] distance of the reached end-effector position from the commanded target, mm.
        yaw_rad: [N] absolute yaw error, radians.
        targets: [N, 4] commanded (x, y, z, yaw) targets.
    """

    position_mm: np.ndarray
    yaw_rad: np.ndarray
    targets: np.ndarray

    def worst(self, n: int = 5) -> str:
        """The ``n`` largest misses as text, for failure messages."""
        order = np.argsort(-self.position_mm)[:n]
        return "; ".join(
            f"target ({', '.join(f'{v:.3f}' for v in self.targets[i])}): {self.position_mm[i]:.1f} mm, {self.yaw_rad[i]:.3f} rad"
            for i in order
        )


def tracking_errors(spec: RobotSpec, variant: RobotVariant | None = None, actions: int = 20, seed: int = 0) -> TrackingErrors:
    """Execute ``actions`` random 5-D actions (up to 3 cm and 0.2 rad each, in the upper half of the
    workspace, away from the table and its objects) and measure how far each ends from its target."""
    from rac_core.sim.env import TabletopEnv
    from rac_core.sim.ik import clip_target

    rng = np.random.default_rng(seed)
    low, high = np.array(spec.workspace.low), np.array(spec.workspace.high)
    mid = low + (high - low) * np.array([0.5, 0.5, 0.75])
    env = TabletopEnv(spec, variant=variant)
    try:
        env.reset(joints=env.joints_for(np.array([*mid, 0.0])), gripper=1.0)
        position, yaw, targets = [], [], []
        for _ in range(actions):
            action = np.array([*rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.2, 0.2), 1.0])
            before = env.ee_pose()
            if not low[2] + 0.5 * (high[2] - low[2]) <= before[2] + action[2] <= high[2]:
                action[2] = -action[2]  # stay in the upper half, clear of objects on the table
            target = clip_target(spec, before, action)
            env.step(action)
            reached = env.ee_pose()
            position.append(1000 * float(np.linalg.norm(reached[:3] - target[:3])))
            yaw.append(abs(float((reached[3] - target[3] + np.pi) % (2 * np.pi) - np.pi)))
            targets.append(target)
    finally:
        env.close()
    return TrackingErrors(np.array(position), np.array(yaw), np.array(targets))
