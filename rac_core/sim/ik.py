"""Single-target inverse kinematics for the simulator's control loop.

:func:`rac_core.robot.ik.solve_ik` is built for batches of hundreds of targets; for the one target of
an environment step its torch overhead (1-3 ms) dwarfs the arithmetic. :class:`ArmIK` runs the same
Levenberg-Marquardt iteration for one target in numpy: the same weighted 6-D error, error-scaled
damping with per-step acceptance, joint-limit freezing, nullspace pull toward ``home`` for redundant
arms, and the same tolerances. Forward kinematics come from the scene's MuJoCo model (compiled from
the same URDF), so one iteration is an ``mj_kinematics`` call and a J x J solve. A target that is not
reached from the warm start is handed to ``solve_ik`` (restarts from home and random
configurations), so results match the batched solver's (tested).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import torch

from rac_core.robot.ik import solve_ik
from rac_core.robot.kinematics import Kinematics, rpy_matrix
from rac_core.robot.spec import RobotSpec
from rac_core.sim.scene import Scene

__all__ = ["ArmIK", "clip_target", "ee_xyzyaw"]

# solve_ik's defaults (rac_core.robot.ik): tolerances, error weighting and damping schedule.
_POSITION_TOLERANCE = 1e-4
_ORIENTATION_TOLERANCE = 1e-3
_ORIENTATION_WEIGHT = 0.2
_NULLSPACE_GAIN = 0.1
_LAMBDA_MIN = 1e-8
_MU_MIN, _MU_MAX = 1e-3, 1e6


def ee_xyzyaw(position: np.ndarray, rotation: np.ndarray, r_down: np.ndarray) -> np.ndarray:
    """(x, y, z, yaw) ``[4]`` of an end-effector frame: ``position [3]``, ``rotation [3, 3]`` (world from ee).

    The yaw is that of :func:`rac_core.robot.kinematics.yaw_of_rotation` relative to ``r_down [3, 3]``.
    """
    rel = rotation @ r_down.T
    return np.array([*position, math.atan2(rel[1, 0] - rel[0, 1], rel[0, 0] + rel[1, 1])])


def clip_target(spec: RobotSpec, ee_pose: np.ndarray, action: np.ndarray) -> np.ndarray:
    """The end-effector target ``[4]`` of ``action`` (2 or 5 values) from ``ee_pose [4]``, clipped to the
    workspace and the yaw limits: :meth:`rac_core.robot.arm.ArmRobot.targets` for one pose."""
    target = np.array(ee_pose, dtype=np.float64)
    target[: min(4, len(action))] += action[:4]
    target[:3] = np.clip(target[:3], spec.workspace.low, spec.workspace.high)
    target[3] = np.clip(target[3], *spec.yaw_limits)
    return target


class ArmIK:
    """Position + yaw IK, gripper pointing down, for one target at a time.

    Args:
        scene: the compiled scene holding the robot (its kinematics are evaluated on a private
            ``MjData``; the simulation's data is never touched).
        kinematics: the robot's torch kinematics (limits, home, and the fallback solver).
        max_iterations: iterations from the warm start before falling back to ``solve_ik``.
    """

    def __init__(self, scene: Scene, kinematics: Kinematics, max_iterations: int = 60) -> None:
        self.kinematics = kinematics
        self.max_iterations = max_iterations
        self.model = scene.model
        self._data = mujoco.MjData(self.model)
        self._qpos = scene.robot.arm_qpos
        self._joints = self.model.dof_jntid[scene.robot.arm_dof]
        self._ee = scene.robot.bodies[kinematics.spec.ee_link]
        self._offset = np.asarray(kinematics.spec.ee_offset, dtype=np.float64)
        self.r_down = rpy_matrix(kinematics.spec.ee_down_rpy)
        self._lower = kinematics.lower.numpy()
        self._upper = kinematics.upper.numpy()
        self._home = kinematics.home.numpy()
        self._eye = np.eye(kinematics.dof)
        self._nullspace = _NULLSPACE_GAIN if kinematics.dof > 6 else 0.0

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool point ``[3]`` (``spec.ee_offset`` in the ee link) and rotation ``[3, 3]`` (world from
        ee) at joints ``q [J]``."""
        self._data.qpos[self._qpos] = q
        mujoco.mj_kinematics(self.model, self._data)
        rotation = self._data.xmat[self._ee].reshape(3, 3).copy()
        return self._data.xpos[self._ee] + rotation @ self._offset, rotation

    def ee_pose(self, q: np.ndarray) -> np.ndarray:
        """(x, y, z, yaw) ``[4]`` at joints ``q [J]``."""
        return ee_xyzyaw(*self.forward(q), self.r_down)

    def solve(self, target: np.ndarray, q_init: np.ndarray) -> tuple[np.ndarray, bool]:
        """Joints ``[J]`` putting the end effector at ``target [4]`` (x, y, z, yaw), warm-started at
        ``q_init [J]``, and whether both tolerances were met."""
        p_target = np.asarray(target[:3], dtype=np.float64)
        c, s = math.cos(target[3]), math.sin(target[3])
        r_target = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ self.r_down
        q_init = np.asarray(q_init, dtype=np.float64)
        q = np.clip(q_init, self._lower, self._upper)
        e, jac, energy, converged = self._evaluate(q, p_target, r_target)
        mu = 1.0
        for _ in range(self.max_iterations):
            if converged:
                return q, True
            q_new = self._step(q, e, jac, energy, mu)
            e_new, jac_new, energy_new, converged_new = self._evaluate(q_new, p_target, r_target)
            if energy_new < energy:
                q, e, jac, energy, converged = q_new, e_new, jac_new, energy_new, converged_new
                mu = max(mu * 0.5, _MU_MIN)
            else:
                mu = min(mu * 4.0, _MU_MAX)
        if converged:
            return q, True
        kin = self.kinematics
        result = solve_ik(
            kin, torch.from_numpy(np.asarray(target, dtype=np.float64))[None], torch.from_numpy(q_init)[None],
            max_iterations=self.max_iterations,
        )
        return result.q[0].numpy(), bool(result.converged[0])

    def _evaluate(self, q: np.ndarray, p_target: np.ndarray, r_target: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """Weighted error [6], weighted Jacobian [6, J], energy and convergence at ``q``."""
        position, rotation = self.forward(q)
        e_pos = p_target - position
        # Rotation taking the current frame to the target: sin(theta) axis = 1/2 sum_k r_k x t_k (columns).
        sin_axis = 0.5 * _cross(rotation, r_target).sum(axis=1)
        cos_theta = 0.5 * (float(np.sum(rotation * r_target)) - 1.0)
        sin_theta = math.sqrt(float(sin_axis @ sin_axis))
        theta = math.atan2(sin_theta, cos_theta)
        scale = theta / sin_theta if sin_theta > 1e-12 else 1.0
        e = np.concatenate([e_pos, (_ORIENTATION_WEIGHT * scale) * sin_axis])
        axes = self._data.xaxis[self._joints].T
        linear = _cross(axes, position[:, None] - self._data.xanchor[self._joints].T)
        jac = np.concatenate([linear, _ORIENTATION_WEIGHT * axes])
        converged = math.sqrt(float(e_pos @ e_pos)) < _POSITION_TOLERANCE and theta < _ORIENTATION_TOLERANCE
        return e, jac, 0.5 * float(e @ e), converged

    def _step(self, q: np.ndarray, e: np.ndarray, jac: np.ndarray, energy: float, mu: float) -> np.ndarray:
        grad = jac.T @ e
        blocked = ((q <= self._lower) & (grad < 0)) | ((q >= self._upper) & (grad > 0))
        free = (~blocked).astype(np.float64)
        jac_free = jac * free
        rhs = grad * free
        null_step = None
        if self._nullspace > 0.0:
            null_step = self._nullspace * (self._home - q) * free
            rhs = rhs - jac_free.T @ (jac_free @ null_step)
        normal = jac_free.T @ jac_free + (mu * energy + _LAMBDA_MIN) * self._eye
        dq = np.linalg.solve(normal, rhs)
        if null_step is not None:
            dq = dq + null_step
        return np.clip(q + dq, self._lower, self._upper)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Column-wise cross products of ``[3, n]`` arrays (np.cross costs ~15 us per call at this size)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
