"""Batched inverse kinematics for the paper's action space: ee position and yaw, gripper pointing down.

:func:`solve_ik` finds joint positions whose end effector is at (x, y, z) (world frame) with the
orientation ``Rz(yaw) @ R_down`` (see :mod:`rac_core.robot.kinematics`), for a whole batch at once.

Method: Levenberg-Marquardt on the 6-D pose error (position in metres, rotation vector scaled by
``orientation_weight`` metres per radian), solved in joint space, ``(J^T J + lambda I) dq = J^T e``.

* Damping follows the error, ``lambda = mu * E + lambda_min`` with ``E = |e|^2 / 2``: large steps are
  tamed far from the target or when it is unreachable, and the step becomes Gauss-Newton (quadratic
  convergence) close to a solution. The floor ``lambda_min`` is 1e-8 m^2 or a multiple of the dtype's
  rounding error on the largest diagonal entry of ``J^T J``, whichever is larger: at a singularity
  (and always for a redundant arm) ``J^T J`` is rank-deficient, and in float32 a 1e-8 floor is below
  the rounding of its entries, so whether the matrix still factorises would depend on the CPU's LAPACK
  kernels. A factorisation that fails anyway counts as a rejected step (``mu`` grows). ``mu`` adapts per sample: a step that does not lower ``E`` is
  rejected and ``mu`` grows, an accepted one lets it shrink, so every sample keeps its best
  configuration so far and never diverges.
* Joint limits: every step is projected onto the limits, and joints at a limit whose error gradient
  points outward are frozen for that step so the other joints carry the motion.
* Redundant arms (J > 6, the Panda) add a step toward ``spec.home`` projected into the Jacobian's
  nullspace, which keeps the elbow near the rest posture without disturbing the task.
* Five-joint arms (the SO-101) reach "pointing down with yaw" exactly although the pose error is 6-D:
  their pitch joints are parallel and horizontal, so the approach axis always lies in the arm's
  vertical plane and the out-of-plane tilt is zero by construction; the least-squares step is then a
  zero-residual problem like the others. The yaw they can reach is bounded by the wrist-roll limits:
  for the SO-101 about +-2.7 rad less the pan angle, so yaw in [-pi/2, pi/2] holds over the whole
  shared workspace; a yaw beyond it returns the closest orientation with ``converged=False``.
* Converged samples leave the batch, so late iterations only pay for the hard samples. Samples not
  converged after ``max_iterations`` restart from ``spec.home`` and then from seeded random
  configurations; the best result (lowest weighted error) is returned.

Everything is deterministic: the same inputs give the same outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from rac_core.robot.kinematics import Kinematics, check_batch

__all__ = ["IKResult", "solve_ik"]


@dataclass(frozen=True)
class IKResult:
    """Solution of a batch of IK problems.

    Attributes:
        q: [B, J] joint positions within the joint limits (the best found where not converged).
        converged: [B] bool, both errors within tolerance.
        position_error: [B] metres, distance of the ee from the target position.
        orientation_error: [B] radians, angle between the ee and the target orientation.
    """

    q: Tensor
    converged: Tensor
    position_error: Tensor
    orientation_error: Tensor


@dataclass
class _Batch:
    """Per-sample state of the samples still being solved (batch-last tensors are [..., n])."""

    ids: Tensor  # [n] rows of the full batch
    q: Tensor  # [n, J]
    p_target: Tensor  # [3, n]
    r_target: Tensor  # [3, 3, n] target frame columns
    e: Tensor  # [6, n] weighted error at q
    jac: Tensor  # [6, J, n] weighted Jacobian at q
    energy: Tensor  # [n] |e|^2 / 2
    position_error: Tensor  # [n]
    orientation_error: Tensor  # [n]
    mu: Tensor  # [n] damping multiplier

    def select(self, keep: Tensor) -> _Batch:
        return _Batch(
            ids=self.ids[keep],
            q=self.q[keep],
            p_target=self.p_target[:, keep],
            r_target=self.r_target[..., keep],
            e=self.e[:, keep],
            jac=self.jac[..., keep],
            energy=self.energy[keep],
            position_error=self.position_error[keep],
            orientation_error=self.orientation_error[keep],
            mu=self.mu[keep],
        )


def _evaluate(kin: Kinematics, q: Tensor, p_target: Tensor, r_target: Tensor, weight: float):
    """Weighted error [6, n], weighted Jacobian [6, J, n], energy, position and orientation errors at q."""
    rot, pos, axes, origins = kin.chain(q)
    e_pos = p_target - pos
    # Rotation taking the current frame to the target: sin(theta) * axis = (1/2) sum_k r_k x t_k.
    sin_axis = 0.5 * torch.linalg.cross(rot, r_target, dim=1).sum(0)
    cos_theta = 0.5 * ((rot * r_target).sum((0, 1)) - 1.0)
    sin_theta = (sin_axis * sin_axis).sum(0).sqrt()  # vector_norm over a leading dim is slow on CPU
    theta = torch.atan2(sin_theta, cos_theta)
    scale = torch.where(sin_theta > 1e-12, theta / sin_theta.clamp_min(1e-12), torch.ones_like(theta))
    e = torch.cat([e_pos, (weight * scale) * sin_axis])
    jac = kin.chain_jacobian(pos, axes, origins)
    jac = torch.cat([jac[:3], weight * jac[3:]])
    return e, jac, 0.5 * (e * e).sum(0), (e_pos * e_pos).sum(0).sqrt(), theta


def solve_ik(
    kin: Kinematics,
    target: Tensor,
    q_init: Tensor,
    *,
    position_tolerance: float = 1e-4,
    orientation_tolerance: float = 1e-3,
    max_iterations: int = 60,
    restarts: int = 2,
    orientation_weight: float = 0.2,
    nullspace_gain: float = 0.1,
    seed: int = 0,
) -> IKResult:
    """Joint positions putting the gripper at ``target``, pointing down, for a batch.

    Args:
        kin: kinematics of the robot.
        target: [B, 4] (x, y, z, yaw): world-frame position in metres and yaw in radians about world
            z relative to ``spec.ee_down_rpy`` (as :meth:`Kinematics.ee_xyzyaw` reports it).
        q_init: [B, J] warm start, normally the current joints; clamped into the joint limits.
        position_tolerance: metres; converged when the position error is below it ...
        orientation_tolerance: radians; ... and the orientation error below this.
        max_iterations: iterations per attempt (the first from ``q_init``, then each restart).
        restarts: further attempts for samples not converged: first from ``spec.home``, then from
            random configurations (seeded by ``seed``).
        orientation_weight: metres per radian weighing rotation against position in the error.
        nullspace_gain: fraction of the way to ``spec.home`` requested per step in the nullspace of
            redundant arms (ignored for J <= 6).
        seed: seed of the random restarts.

    Returns:
        :class:`IKResult`, computed in ``target``'s dtype and on its device; never NaN.

    Raises:
        ValueError: ``target`` or ``q_init`` has the wrong shape or non-finite rows (named).
    """
    check_batch(target, 4, "target")
    check_batch(q_init, kin.dof, "q_init")
    if q_init.shape[0] != target.shape[0]:
        raise ValueError(f"q_init has {q_init.shape[0]} rows for {target.shape[0]} targets")
    with torch.no_grad():
        lower, upper = kin.lower.to(target), kin.upper.to(target)
        p_target = target[:, :3].T.contiguous()
        r_target = kin.target_rotation(target[:, 3]).permute(2, 1, 0).contiguous()
        q = torch.minimum(torch.maximum(q_init.to(target), lower), upper)
        solver = _Solver(kin, lower, upper, position_tolerance, orientation_tolerance, max_iterations, orientation_weight, nullspace_gain)
        q, energy, position_error, orientation_error = solver.run(q, p_target, r_target)
        generator = torch.Generator(device=target.device).manual_seed(seed)
        low, high = lower.clamp_min(-math.pi), upper.clamp_max(math.pi)
        for attempt in range(restarts):
            todo = torch.nonzero(~solver.converged(position_error, orientation_error)).flatten()
            if todo.numel() == 0:
                break
            if attempt == 0:
                start = kin.home.to(target).expand(todo.numel(), kin.dof)
            else:
                u = torch.rand(todo.numel(), kin.dof, generator=generator, device=target.device, dtype=target.dtype)
                start = low + u * (high - low)
            q_r, energy_r, pos_r, ori_r = solver.run(start, p_target[:, todo], r_target[..., todo])
            better = energy_r < energy[todo]
            rows = todo[better]
            q[rows], energy[rows] = q_r[better], energy_r[better]
            position_error[rows], orientation_error[rows] = pos_r[better], ori_r[better]
        converged = solver.converged(position_error, orientation_error)
    return IKResult(q=q, converged=converged, position_error=position_error, orientation_error=orientation_error)


class _Solver:
    """One Levenberg-Marquardt attempt for a batch (see the module docstring)."""

    _LAMBDA_MIN = 1e-8  # m^2: keeps the normal equations solvable at singularities ...
    _LAMBDA_EPS = 64.0  # ... and this many rounding errors of J^T J's largest diagonal entry
    _MU_MIN, _MU_MAX = 1e-3, 1e6
    _COMPACT = 0.25  # drop converged samples once they are this fraction of the batch

    def __init__(
        self,
        kin: Kinematics,
        lower: Tensor,
        upper: Tensor,
        position_tolerance: float,
        orientation_tolerance: float,
        max_iterations: int,
        weight: float,
        nullspace_gain: float,
    ) -> None:
        self.kin, self.lower, self.upper = kin, lower, upper
        self.position_tolerance, self.orientation_tolerance = position_tolerance, orientation_tolerance
        self.max_iterations, self.weight = max_iterations, weight
        self.nullspace_gain = nullspace_gain if kin.dof > 6 else 0.0
        self.home = kin.home.to(lower)
        self.eye = torch.eye(kin.dof, dtype=lower.dtype, device=lower.device)

    def converged(self, position_error: Tensor, orientation_error: Tensor) -> Tensor:
        return (position_error < self.position_tolerance) & (orientation_error < self.orientation_tolerance)

    def run(self, q: Tensor, p_target: Tensor, r_target: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Solve from ``q`` [n, J]; returns q [n, J], energy, position and orientation errors [n]."""
        n = q.shape[0]
        e, jac, energy, pos_err, ori_err = _evaluate(self.kin, q, p_target, r_target, self.weight)
        state = _Batch(
            ids=torch.arange(n, device=q.device), q=q.clone(), p_target=p_target, r_target=r_target, e=e, jac=jac,
            energy=energy, position_error=pos_err, orientation_error=ori_err, mu=torch.ones_like(energy),
        )
        out_q, out_energy, out_pos, out_ori = q.clone(), energy.clone(), pos_err.clone(), ori_err.clone()

        def write_back(s: _Batch) -> None:
            out_q[s.ids], out_energy[s.ids] = s.q, s.energy
            out_pos[s.ids], out_ori[s.ids] = s.position_error, s.orientation_error

        for _ in range(self.max_iterations):
            done = self.converged(state.position_error, state.orientation_error)
            n_done = int(done.sum())
            if n_done == state.ids.numel():
                break
            if n_done >= self._COMPACT * state.ids.numel():
                write_back(state.select(done))
                state = state.select(~done)
            state = self._step(state)
        write_back(state)
        return out_q, out_energy, out_pos, out_ori

    def _step(self, s: _Batch) -> _Batch:
        # Batch-last products: small batched matmuls are slower than broadcasting on CPU.
        grad = (s.jac * s.e[:, None]).sum(0)  # [J, n] = J^T e, the descent direction
        q = s.q.T
        blocked = ((q <= self.lower[:, None]) & (grad < 0)) | ((q >= self.upper[:, None]) & (grad > 0))
        free = (~blocked).to(q.dtype)
        jac = s.jac * free
        rhs = grad * free
        null_step = None
        if self.nullspace_gain > 0.0:
            null_step = self.nullspace_gain * (self.home[:, None] - q) * free
            rhs = rhs - (jac * (jac * null_step).sum(1)[:, None]).sum(0)
        gram = (jac[:, :, None] * jac[:, None]).sum(0)  # [J, J, n] = J^T J
        dq = _damped_solve(gram, rhs, s.mu * s.energy + self._LAMBDA_MIN, self._LAMBDA_EPS, self.eye)
        if null_step is not None:
            dq = dq + null_step.T
        q_new = torch.minimum(torch.maximum(s.q + dq, self.lower), self.upper)
        e, jac_new, energy, pos_err, ori_err = _evaluate(self.kin, q_new, s.p_target, s.r_target, self.weight)
        accept = energy < s.energy  # NaN energies (and failed factorisations) are rejected too
        return _Batch(
            ids=s.ids,
            q=torch.where(accept[:, None], q_new, s.q),
            p_target=s.p_target,
            r_target=s.r_target,
            e=torch.where(accept[None], e, s.e),
            jac=torch.where(accept[None, None], jac_new, s.jac),
            energy=torch.where(accept, energy, s.energy),
            position_error=torch.where(accept, pos_err, s.position_error),
            orientation_error=torch.where(accept, ori_err, s.orientation_error),
            mu=torch.where(accept, (s.mu * 0.5).clamp_min(self._MU_MIN), (s.mu * 4.0).clamp_max(self._MU_MAX)),
        )


def _damped_solve(gram: Tensor, rhs: Tensor, damping: Tensor, eps_multiple: float, eye: Tensor) -> Tensor:
    """``dq [n, J]`` solving ``(J^T J + lambda I) dq = rhs`` per sample, never raising.

    Args:
        gram: [J, J, n] ``J^T J``, symmetric positive semi-definite.
        rhs: [J, n].
        damping: [n] requested ``lambda``; raised to ``eps_multiple`` rounding errors of the largest
            diagonal entry so the damped matrix is positive definite in the tensors' dtype.
        eps_multiple: that multiple.
        eye: [J, J] identity in the tensors' dtype.

    Samples whose matrix still fails to factorise get NaN, which the caller rejects as a step.
    """
    eps = torch.finfo(gram.dtype).eps
    diagonal = torch.diagonal(gram, dim1=0, dim2=1)  # [n, J]
    lam = torch.maximum(damping, eps_multiple * eps * diagonal.amax(1))
    normal = gram.permute(2, 0, 1) + lam[:, None, None] * eye  # [n, J, J]
    dq, info = torch.linalg.solve_ex(normal, rhs.T)
    return torch.where((info == 0)[:, None], dq, torch.full_like(dq, math.nan))
