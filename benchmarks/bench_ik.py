"""IK solves/s: batched torch solver vs per-target pinocchio damped-least-squares loops.

All solvers get the same targets, the same warm starts and the same criterion (position error below
``--position-tol`` and orientation error below ``--orientation-tol``), the same iteration budget and
the same restart policy (once more from ``spec.home`` for targets not converged). Two pinocchio
loops run on pinocchio's C++ kinematics: one with the torch solver's step rule (error-scaled
damping with step acceptance, joint-limit freezing, nullspace pull to home for the 7-DoF Panda), and
a textbook DLS (fixed damping ``--plain-damping``, full steps clamped to the limits), which does
less work per iteration. Two scenarios:

* ``global``: targets uniform in the workspace (yaw uniform in +-pi/2), every solve from ``spec.home``;
* ``step``: the MPC case, from random solved configurations to targets displaced by up to 3.5 cm
  and 0.3 rad in yaw (clipped to the workspace).

Times are medians over ``--repeats`` runs, measured in alternation so that load from other
processes hits both alike. ``OMP_WAIT_POLICY`` defaults to ``PASSIVE`` here: with OpenMP's default
spin-waiting, torch's idle worker threads compete with the main thread whenever the cores are shared,
which slowed the batched solve by 4x-60x on a busy 2-core machine. Run by hand::

    python benchmarks/bench_ik.py --robots so101 franka ur5 --targets 1500
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # read once, when torch loads OpenMP

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
import torch  # noqa: E402

from rac_core.build import registered_spec  # noqa: E402
from rac_core.robot.ik import solve_ik  # noqa: E402
from rac_core.robot.kinematics import Kinematics, rpy_matrix  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.urdf import load_urdf  # noqa: E402


def _robot(name: str) -> RobotSpec:
    try:
        return registered_spec(name)[0]
    except KeyError as exc:
        raise SystemExit(str(exc)) from None


class PinocchioIK:
    """Per-target IK on pinocchio: the torch solver's step rule, one target at a time."""

    def __init__(self, spec: RobotSpec, kin: Kinematics, args: argparse.Namespace) -> None:
        full = pin.buildModelFromXML(load_urdf(spec))
        locked = [full.getJointId(n) for n in spec.gripper_joints]
        self.model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        self.data = self.model.createData()
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        if names != list(spec.arm_joints):
            raise SystemExit(f"pinocchio joint order {names} differs from {list(spec.arm_joints)}")
        self.frame = self.model.getFrameId(spec.ee_link)
        self.base = pin.SE3(rpy_matrix((0.0, 0.0, spec.base_yaw)), np.array(spec.base_position))
        self.r_down = rpy_matrix(spec.ee_down_rpy)
        self.lower, self.upper, self.home = kin.lower.numpy(), kin.upper.numpy(), kin.home.numpy()
        self.redundant = kin.dof > 6
        self.args = args

    def _error(self, q: np.ndarray, p_t: np.ndarray, r_t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        jac = pin.computeFrameJacobian(self.model, self.data, q, self.frame, pin.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacement(self.model, self.data, self.frame)
        pose = self.base * self.data.oMf[self.frame]
        rb = self.base.rotation
        e_pos = p_t - pose.translation
        e_rot = pin.log3(r_t @ pose.rotation.T)
        w = self.args.orientation_weight
        e = np.concatenate([e_pos, w * e_rot])
        jac = np.vstack([rb @ jac[:3], w * (rb @ jac[3:])])
        return e, jac, float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))

    def _attempt(self, q: np.ndarray, p_t: np.ndarray, r_t: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        a = self.args
        e, jac, pos, ori = self._error(q, p_t, r_t)
        energy, mu = 0.5 * float(e @ e), 1.0
        eye = np.eye(len(q))
        for _ in range(a.max_iterations):
            if pos < a.position_tol and ori < a.orientation_tol:
                break
            grad = jac.T @ e
            blocked = ((q <= self.lower) & (grad < 0)) | ((q >= self.upper) & (grad > 0))
            jac_free = jac * ~blocked
            rhs = np.where(blocked, 0.0, grad)
            null = None
            if self.redundant:
                null = np.where(blocked, 0.0, a.nullspace_gain * (self.home - q))
                rhs = rhs - jac_free.T @ (jac_free @ null)
            dq = np.linalg.solve(jac_free.T @ jac_free + (mu * energy + 1e-8) * eye, rhs)
            if null is not None:
                dq += null
            q_new = np.clip(q + dq, self.lower, self.upper)
            e_new, jac_new, pos_new, ori_new = self._error(q_new, p_t, r_t)
            energy_new = 0.5 * float(e_new @ e_new)
            if energy_new < energy:
                q, e, jac, pos, ori, energy, mu = q_new, e_new, jac_new, pos_new, ori_new, energy_new, max(mu * 0.5, 1e-3)
            else:
                mu = min(mu * 4.0, 1e6)
        return q, energy, pos, ori

    def _attempt_plain(self, q: np.ndarray, p_t: np.ndarray, r_t: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """Textbook DLS: fixed damping, full step, clamp; no step control."""
        a = self.args
        eye6 = np.eye(6)
        for _ in range(a.max_iterations):
            e, jac, pos, ori = self._error(q, p_t, r_t)
            if pos < a.position_tol and ori < a.orientation_tol:
                break
            q = np.clip(q + jac.T @ np.linalg.solve(jac @ jac.T + a.plain_damping * eye6, e), self.lower, self.upper)
        else:
            e, jac, pos, ori = self._error(q, p_t, r_t)
        return q, 0.5 * float(e @ e), pos, ori

    def solve(self, targets: np.ndarray, q_init: np.ndarray, plain: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Converged flags, position and orientation errors for [B, 4] targets from [B, J] starts."""
        a = self.args
        attempt = self._attempt_plain if plain else self._attempt
        converged, pos_err, ori_err = np.zeros(len(targets), bool), np.zeros(len(targets)), np.zeros(len(targets))
        for i, (target, q0) in enumerate(zip(targets, q_init)):
            c, s = math.cos(target[3]), math.sin(target[3])
            r_t = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ self.r_down
            _, energy, pos, ori = attempt(np.clip(q0, self.lower, self.upper), target[:3], r_t)
            if not (pos < a.position_tol and ori < a.orientation_tol):
                _, energy2, pos2, ori2 = attempt(self.home.copy(), target[:3], r_t)
                if energy2 < energy:
                    pos, ori = pos2, ori2
            converged[i] = pos < a.position_tol and ori < a.orientation_tol
            pos_err[i], ori_err[i] = pos, ori
        return converged, pos_err, ori_err


def _scenario(name: str, spec: RobotSpec, kin: Kinematics, n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """[n, 4] float64 targets and [n, J] warm starts."""
    g = torch.Generator().manual_seed(seed)
    low = torch.tensor(spec.workspace.low, dtype=torch.float64)
    high = torch.tensor(spec.workspace.high, dtype=torch.float64)

    def uniform(k: int) -> torch.Tensor:
        xyz = low + torch.rand(k, 3, generator=g, dtype=torch.float64) * (high - low)
        yaw = (torch.rand(k, 1, generator=g, dtype=torch.float64) * 2 - 1) * (math.pi / 2)
        return torch.cat([xyz, yaw], dim=1)

    home = kin.home[None].expand(n, kin.dof)
    if name == "global":
        return uniform(n), home.clone()
    start = solve_ik(kin, uniform(n), home)
    pose = kin.ee_xyzyaw(start.q)
    step = (torch.rand(n, 4, generator=g, dtype=torch.float64) * 2 - 1) * torch.tensor([0.035, 0.035, 0.035, 0.3], dtype=torch.float64)
    target = pose + step
    target[:, :3] = torch.minimum(torch.maximum(target[:, :3], low), high)
    return target, start.q


def _elapsed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _bench_case(robot: str, scenario: str, kin: Kinematics, pin_ik: PinocchioIK, args: argparse.Namespace) -> list[str]:
    """Table rows of the three solvers on one robot and scenario."""
    dtype = getattr(torch, args.dtype)
    target, q_init = _scenario(scenario, kin.spec, kin, args.targets, args.seed)
    t_torch, q_torch = target.to(dtype), q_init.to(dtype)
    t_np, q_np = target.numpy(), q_init.numpy()

    def run_torch() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = solve_ik(
            kin, t_torch, q_torch, position_tolerance=args.position_tol, orientation_tolerance=args.orientation_tol,
            max_iterations=args.max_iterations, restarts=1, orientation_weight=args.orientation_weight,
            nullspace_gain=args.nullspace_gain,
        )
        return r.converged.numpy(), r.position_error.double().numpy(), r.orientation_error.double().numpy()

    solvers: dict[str, Callable[[], tuple[np.ndarray, np.ndarray, np.ndarray]]] = {
        f"torch batched ({args.dtype})": run_torch,
        "pinocchio loop, same LM rule": lambda: pin_ik.solve(t_np, q_np, plain=False),
        "pinocchio loop, textbook DLS": lambda: pin_ik.solve(t_np, q_np, plain=True),
    }
    results = {name: fn() for name, fn in solvers.items()}  # warm-up, and the accuracy numbers
    times: dict[str, list[float]] = {name: [] for name in solvers}
    for _ in range(args.repeats):
        for name, fn in solvers.items():
            times[name].append(_elapsed(fn))
    medians = {name: statistics.median(t) for name, t in times.items()}
    torch_time = medians[next(iter(solvers))]
    return [
        f"| {robot} | {scenario} | {name} | {medians[name] * 1e3:.1f} | {args.targets / medians[name]:,.0f} "
        f"| {medians[name] / torch_time:.1f}x | {converged.mean():.2%} | {np.median(pos):.1e} | {ori.max():.1e} |"
        for name, (converged, pos, ori) in results.items()
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=["so101", "franka", "ur5"])
    parser.add_argument("--targets", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dtype", choices=["float32", "float64"], default="float64")
    parser.add_argument("--position-tol", type=float, default=1e-4)
    parser.add_argument("--orientation-tol", type=float, default=1e-3)
    parser.add_argument("--max-iterations", type=int, default=60)
    parser.add_argument("--orientation-weight", type=float, default=0.2)
    parser.add_argument("--nullspace-gain", type=float, default=0.1)
    parser.add_argument("--plain-damping", type=float, default=1e-4, help="m^2, textbook DLS baseline")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    rows = [
        "| robot | scenario | solver | ms per batch | solves/s | torch speed-up | converged | median pos err (m) | max ori err (rad) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for robot in args.robots:
        spec = _robot(robot)
        kin = Kinematics.from_spec(spec)
        pin_ik = PinocchioIK(spec, kin, args)
        for scenario in ("global", "step"):
            for row in _bench_case(robot, scenario, kin, pin_ik, args):
                rows.append(row)
                print(row, flush=True)
    print()
    print(
        f"{args.targets} targets per robot and scenario, torch threads {args.threads}, "
        f"OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}, median of {args.repeats} runs; converged = position < "
        f"{args.position_tol:g} m and orientation < {args.orientation_tol:g} rad; load average "
        f"{' '.join(f'{v:.1f}' for v in os.getloadavg())}"
    )
    print("\n".join(rows))


if __name__ == "__main__":
    main()
