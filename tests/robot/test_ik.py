"""Batched IK on the shipped robots: accuracy, reachability of the shared workspace, failure modes."""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from rac_core.build import registered_spec
from rac_core.robot.ik import _damped_solve, solve_ik
from rac_core.robot.kinematics import Kinematics
from rac_core.robot.spec import RobotSpec

ROBOTS = ("so101", "franka", "ur5")
# Yaws the IK is specified for: the SO-101's wrist roll covers about +-2.8 rad, so +-pi/2 holds
# everywhere in the workspace for all robots.
YAW_RANGE = math.pi / 2


def robot_spec(name: str) -> RobotSpec:
    return registered_spec(name)[0]


def uniform_targets(spec: RobotSpec, n: int, seed: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    low, high = torch.tensor(spec.workspace.low, dtype=dtype), torch.tensor(spec.workspace.high, dtype=dtype)
    xyz = low + torch.rand(n, 3, generator=g, dtype=dtype) * (high - low)
    yaw = (torch.rand(n, 1, generator=g, dtype=dtype) * 2 - 1) * YAW_RANGE
    return torch.cat([xyz, yaw], dim=1)


def achieved_errors(kin: Kinematics, q: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Position error and orientation angle recomputed from forward kinematics, independently of the solver."""
    pose = kin.ee_pose(q)
    pos = (pose[:, :3, 3] - target[:, :3]).norm(dim=1)
    rel = kin.target_rotation(target[:, 3]).transpose(1, 2) @ pose[:, :3, :3]
    cos = ((rel.diagonal(dim1=1, dim2=2).sum(1) - 1) / 2).clamp(-1, 1)
    return pos, torch.arccos(cos)


def assert_within_limits(kin: Kinematics, q: torch.Tensor) -> None:
    assert bool(torch.isfinite(q).all())
    assert bool((q >= kin.lower.to(q)).all() and (q <= kin.upper.to(q)).all())


@pytest.fixture(params=ROBOTS)
def kin(request) -> Kinematics:
    return Kinematics.from_spec(robot_spec(request.param))


def test_uniform_workspace_targets_converge_from_home(kin: Kinematics) -> None:
    target = uniform_targets(kin.spec, 1500, seed=0)
    result = solve_ik(kin, target, kin.home[None].expand(1500, kin.dof))
    pos, ori = achieved_errors(kin, result.q, target)
    assert float((pos < 1e-3).double().mean()) >= 0.99
    assert float(((pos < 1e-3) & (ori < 1e-3)).double().mean()) >= 0.99
    assert float(result.converged.double().mean()) >= 0.99
    # The reported errors are the true ones.
    torch.testing.assert_close(result.position_error, pos, atol=1e-9, rtol=0)
    torch.testing.assert_close(result.orientation_error, ori, atol=1e-6, rtol=0)
    assert_within_limits(kin, result.q)


def test_workspace_grid_is_reachable_pointing_down(kin: Kinematics) -> None:
    """The shared workspace box, corners and faces included, at five yaws: >= 99% reachable."""
    low, high = kin.spec.workspace.low, kin.spec.workspace.high
    axes = [torch.linspace(lo, hi, n, dtype=torch.float64).tolist() for lo, hi, n in zip(low, high, (7, 7, 5))]
    yaws = torch.linspace(-YAW_RANGE, YAW_RANGE, 5, dtype=torch.float64).tolist()
    target = torch.tensor(list(itertools.product(*axes, yaws)), dtype=torch.float64)
    result = solve_ik(kin, target, kin.home[None].expand(len(target), kin.dof))
    pos, ori = achieved_errors(kin, result.q, target)
    reached = (pos < 1e-3) & (ori < 1e-3)
    assert float(reached.double().mean()) >= 0.99, target[~reached][:10]


def test_float32_solves_too(kin: Kinematics) -> None:
    target = uniform_targets(kin.spec, 300, seed=1, dtype=torch.float32)
    result = solve_ik(kin, target, kin.home.float()[None].expand(300, kin.dof))
    assert result.q.dtype == torch.float32
    pos, ori = achieved_errors(kin, result.q.double(), target.double())
    assert float(((pos < 1e-3) & (ori < 1e-3)).double().mean()) >= 0.99


def test_float32_near_singular_targets_never_fail(kin: Kinematics) -> None:
    """Float32 at the rounding floor and at full stretch: rank-deficient normal equations on every CPU.

    With zero tolerances the solver keeps iterating at an exact solution (the error, and so the
    damping, at rounding level); targets pushed out to and past the arm's reach stretch it straight.
    Neither may raise, and the solved rows must stay solved.
    """
    target64 = uniform_targets(kin.spec, 100, seed=3)
    solved = solve_ik(kin, target64, kin.home[None].expand(100, kin.dof))
    target = target64.float()
    at_floor = solve_ik(kin, target, solved.q.float(), position_tolerance=0.0, orientation_tolerance=0.0, max_iterations=30, restarts=0)
    pos, ori = achieved_errors(kin, at_floor.q.double(), target64)
    assert bool(((pos < 1e-3) & (ori < 1e-3))[solved.converged].all())
    base = torch.tensor(kin.spec.base_position, dtype=torch.float32)
    reach = target.clone()
    for scale in (1.5, 2.0, 3.0):
        reach[:, :2] = base[:2] + scale * (target[:, :2] - base[:2])
        result = solve_ik(kin, reach, solved.q.float(), position_tolerance=0.0, orientation_tolerance=0.0, max_iterations=30)
        assert_within_limits(kin, result.q)
        assert bool(torch.isfinite(result.position_error).all())


def test_damped_solve_survives_exactly_singular_matrices() -> None:
    """Integer rank-1 J^T J is exactly singular in float32 on any CPU: the floor makes it solvable;
    a matrix that still cannot factorise (all zero, no damping) gives NaN for the caller to reject."""
    v = torch.tensor([[1.0, 2.0, 0.0, 3.0, 1.0, 0.0, 2.0]], dtype=torch.float32)
    gram = (v.T @ v)[:, :, None].expand(7, 7, 4).contiguous()
    rhs = v.T.expand(7, 4).contiguous()
    eye = torch.eye(7, dtype=torch.float32)
    dq = _damped_solve(gram, rhs, torch.zeros(4), 64.0, eye)
    assert bool(torch.isfinite(dq).all())
    # It solves the damped system it reports (backward error: CPU-independent, unlike the null-space part of dq).
    lam = 64.0 * torch.finfo(torch.float32).eps * float(gram[..., 0].diagonal().max())
    residual = (gram[..., 0] + lam * eye) @ dq[0] - rhs[:, 0]
    assert float(residual.norm() / rhs[:, 0].norm()) < 1e-3
    assert float(dq[0] @ v[0]) > 0  # a descent step along what J^T J sees
    zero = _damped_solve(torch.zeros(7, 7, 2), torch.ones(7, 2), torch.zeros(2), 64.0, eye)
    assert bool(torch.isnan(zero).all())


def test_warm_start_small_step_stays_close(kin: Kinematics) -> None:
    """The MPC case: from the current joints, a 2 cm step moves the joints a little, not to another branch."""
    start = solve_ik(kin, uniform_targets(kin.spec, 200, seed=2), kin.home[None].expand(200, kin.dof))
    target = kin.ee_xyzyaw(start.q) + torch.tensor([0.02, -0.01, 0.01, 0.1], dtype=torch.float64)
    target[:, :3] = target[:, :3].clamp(torch.tensor(kin.spec.workspace.low), torch.tensor(kin.spec.workspace.high))
    result = solve_ik(kin, target, start.q)
    assert float(result.converged.double().mean()) >= 0.99
    assert float((result.q - start.q).abs().max()) < 0.5


def test_target_at_the_current_pose_returns_the_current_joints(kin: Kinematics) -> None:
    q = kin.home[None].repeat(3, 1)
    result = solve_ik(kin, kin.ee_xyzyaw(q), q)
    assert bool(result.converged.all())
    torch.testing.assert_close(result.q, q, atol=1e-6, rtol=0)


def test_unreachable_target_returns_best_effort_without_nan(kin: Kinematics) -> None:
    home = kin.home[None].expand(3, kin.dof)
    reachable = kin.ee_xyzyaw(kin.home[None])[0]
    far = torch.tensor([3.0, 0.0, 0.5, 0.0], dtype=torch.float64)
    below = torch.tensor([0.0, 0.0, -2.0, 0.0], dtype=torch.float64)
    target = torch.stack([far, reachable, below])
    result = solve_ik(kin, target, home)
    assert result.converged.tolist() == [False, True, False]
    assert_within_limits(kin, result.q)
    for values in (result.position_error, result.orientation_error):
        assert bool(torch.isfinite(values).all())
    # Best effort: much closer to the far target than the start was.
    start_distance = float((kin.ee_pose(kin.home[None])[0, :3, 3] - far[:3]).norm())
    assert float(result.position_error[0]) < start_distance - 0.2


def test_so101_yaw_is_limited_by_the_wrist_roll() -> None:
    """Yaw pi needs a wrist roll beyond its limits: position is met, the orientation is the closest reachable."""
    kin = Kinematics.from_spec(robot_spec("so101"))
    target = torch.tensor([[0.0, 0.0, 0.05, math.pi], [0.0, 0.0, 0.05, YAW_RANGE]], dtype=torch.float64)
    result = solve_ik(kin, target, kin.home[None].expand(2, kin.dof))
    assert result.converged.tolist() == [False, True]
    assert 0.05 < float(result.orientation_error[0]) < 0.6
    assert_within_limits(kin, result.q)


def test_deterministic(kin: Kinematics) -> None:
    target = uniform_targets(kin.spec, 100, seed=3)
    target[0] = torch.tensor([3.0, 0.0, 0.0, 0.0])  # exercises the random restarts
    first = solve_ik(kin, target, kin.home[None].expand(100, kin.dof))
    second = solve_ik(kin, target, kin.home[None].expand(100, kin.dof))
    assert torch.equal(first.q, second.q) and torch.equal(first.converged, second.converged)


def test_non_finite_targets_name_their_rows() -> None:
    kin = Kinematics.from_spec(robot_spec("ur5"))
    target = uniform_targets(kin.spec, 5, seed=4)
    target[1, 0], target[4, 3] = math.nan, math.inf
    with pytest.raises(ValueError, match=r"target has non-finite values in rows \[1, 4\]"):
        solve_ik(kin, target, kin.home[None].expand(5, kin.dof))
    with pytest.raises(ValueError, match=r"q_init has 4 rows for 5 targets"):
        solve_ik(kin, uniform_targets(kin.spec, 5, seed=4), kin.home[None].expand(4, kin.dof))
    with pytest.raises(ValueError, match=r"shape \[B, 4\]"):
        solve_ik(kin, target[:, :3], kin.home[None].expand(5, kin.dof))
