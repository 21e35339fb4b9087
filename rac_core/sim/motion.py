"""How one action moves the arm: the actuator commands for every physics substep of a step.

The joint reference follows a minimum-jerk profile from the joints at the start of the step to the
IK target, reaching it at ``ramp_fraction`` of the step and holding it for the rest. The position
actuators (``tau = kp (ctrl - q) - kv qdot``) would lag such a moving reference by about
``2 qdot / omega``, so the command adds the feed-forward that makes the reference an exact solution
of the arm's joint-space dynamics at the start pose: ``ctrl = q_ref + (kv qdot_ref + M qddot_ref) / kp``
with ``M`` the arm's inertia matrix there (gravity is compensated in the model). At the end of a
0.2 s step the end effector is then within about 1 mm of its target (median; a few mm at most),
against 5-7 mm (up to 15 mm) when the reference alone is commanded.

Everything is a pure function of the start state, so stepping the environment and
:meth:`rac_core.sim.env.TabletopEnv.simulate` compute identical commands.
"""

from __future__ import annotations

import mujoco
import numpy as np

from rac_core.robot.spec import RobotSpec
from rac_core.sim.scene import Scene

__all__ = ["JointMotion"]


class JointMotion:
    """Actuator commands for one action of ``substeps`` physics steps.

    Args:
        scene: the compiled scene (its model's position actuators drive the robot).
        substeps: physics steps per action.
        ramp_fraction: share of the step over which the reference moves (the rest settles).
    """

    def __init__(self, scene: Scene, substeps: int, ramp_fraction: float = 0.6) -> None:
        if not 0.0 < ramp_fraction <= 1.0:
            raise ValueError(f"ramp_fraction must be in (0, 1], got {ramp_fraction}")
        self.model = scene.model
        self.substeps = substeps
        ids = scene.robot
        self._arm_qpos, self._arm_dof = ids.arm_qpos, ids.arm_dof
        self._arm_act, self._grip_act, self._grip_actuated = ids.arm_actuators, ids.gripper_actuators, ids.gripper_actuated
        self._kp = self.model.actuator_gainprm[ids.arm_actuators, 0].copy()
        self._kv = -self.model.actuator_biasprm[ids.arm_actuators, 2].copy()
        spec: RobotSpec = scene.handles.robot
        self._grip_open = np.asarray(spec.gripper_open, dtype=np.float64)
        self._grip_closed = np.asarray(spec.gripper_closed, dtype=np.float64)
        self._data = mujoco.MjData(self.model)
        self._inertia = np.zeros((self.model.nv, self.model.nv))
        duration = ramp_fraction * substeps * self.model.opt.timestep
        # The command of substep i holds from t_i to t_i + dt; it aims at the reference at t_i + dt.
        tau = np.minimum(1.0, (np.arange(substeps) + 1.0) * self.model.opt.timestep / duration)
        moving = (tau < 1.0).astype(np.float64)
        self._s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        self._sd = moving * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
        self._sdd = moving * (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2

    def gripper_joints(self, gripper: np.ndarray | float) -> np.ndarray:
        """Finger joint positions ``[..., G]`` of gripper commands ``[...]`` in [0, 1] (0 open)."""
        g = np.clip(np.asarray(gripper, dtype=np.float64), 0.0, 1.0)[..., None]
        return self._grip_open + g * (self._grip_closed - self._grip_open)

    def controls(self, qpos: np.ndarray, ctrl: np.ndarray, q_target: np.ndarray, gripper: np.ndarray) -> np.ndarray:
        """Commands ``[B, substeps, nu]`` moving B simulations to their targets.

        Args:
            qpos: [B, nq] positions at the start of the step.
            ctrl: [B, nu] current commands (actuators other than the robot's keep theirs).
            q_target: [B, J] arm joint targets.
            gripper: [B] gripper commands in [0, 1].
        """
        B = qpos.shape[0]
        q_start = qpos[:, self._arm_qpos]
        dq = q_target - q_start
        accel = np.stack([self._arm_inertia(qpos[b]) @ dq[b] for b in range(B)])  # M dq, [B, J]
        out = np.repeat(ctrl[:, None, :], self.substeps, axis=1)
        arm = (
            q_start[:, None]
            + self._s[None, :, None] * dq[:, None]
            + (self._sd[None, :, None] * (self._kv * dq)[:, None] + self._sdd[None, :, None] * accel[:, None]) / self._kp
        )
        out[:, :, self._arm_act] = arm
        if len(self._grip_act):
            out[:, :, self._grip_act] = self.gripper_joints(gripper)[:, None, self._grip_actuated]
        return out

    def _arm_inertia(self, qpos: np.ndarray) -> np.ndarray:
        """The arm's joint-space inertia [J, J] (armature included) at positions ``qpos [nq]``."""
        d = self._data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_crb(self.model, d)
        mujoco.mj_fullM(self.model, d, self._inertia)
        return self._inertia[np.ix_(self._arm_dof, self._arm_dof)]
