"""Differentiable forward kinematics of a robot arm, in the shared world frame.

The kinematic tree is read from URDF text (:func:`rac_core.robot.urdf.load_urdf`, so morphology
variants change the kinematics too) and evaluated with plain torch operations: every output is
differentiable with respect to the joint positions, runs on any device and follows the dtype of its
input (float32 or float64).

Two evaluators share the parsed tree:

* the *arm chain* (root to ``spec.ee_link``) for :meth:`Kinematics.ee_pose` and
  :meth:`Kinematics.jacobian`, the inner loop of IK. Each joint's axis is folded into constant
  transforms so that every joint becomes a rotation about its local z, applied as a two-column mix,
  and the batch is kept in the last dimension so each step is a handful of contiguous vector ops;
* the *tree* for :meth:`Kinematics.link_poses`: every link, fingers included, with URDF ``<mimic>``
  joints following their master.

Orientation convention: "gripper pointing down with yaw psi" is the rotation
``Rz(psi) @ R_down`` with ``R_down`` from ``spec.ee_down_rpy`` (URDF fixed-axis roll-pitch-yaw,
``R = Rz(yaw) Ry(pitch) Rx(roll)``); :meth:`Kinematics.ee_xyzyaw` inverts it and IK targets use it.
The shipped robots choose ``R_down`` so that the tool's approach axis points to -z and, at yaw 0, the
gripper closes along world x (the direction the robots face): Panda fingers (tool y) and the SO-101
jaw (tool x) alike; for the gripperless UR5, yaw 0 puts the flange x axis along world -y.

Why one module: both evaluators share the parsed kinematic tree and the spec's placement in the
world frame.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from rac_core.robot.spec import RobotSpec
from rac_core.robot.urdf import load_urdf, rpy_matrix
from rac_core.robot.variants import RobotVariant

__all__ = ["Kinematics", "check_batch", "down_rotation", "rpy_matrix", "yaw_of_rotation"]

_MOVABLE = ("revolute", "continuous", "prismatic")
_SUPPORTED = (*_MOVABLE, "fixed")


def down_rotation(yaw: Tensor, r_down: Tensor) -> Tensor:
    """Gripper-down orientation with the given yaw: ``Rz(yaw) @ r_down``.

    Args:
        yaw: [B] radians about world z.
        r_down: [3, 3] orientation at yaw 0 (same dtype/device as ``yaw``).

    Returns:
        [B, 3, 3] rotations.
    """
    c, s = torch.cos(yaw), torch.sin(yaw)
    row0 = c[:, None] * r_down[0] - s[:, None] * r_down[1]
    row1 = s[:, None] * r_down[0] + c[:, None] * r_down[1]
    return torch.stack([row0, row1, r_down[2].expand_as(row0)], dim=1)


def yaw_of_rotation(rotation: Tensor, r_down: Tensor) -> Tensor:
    """Yaw of ``rotation`` relative to the gripper-down orientation ``r_down``.

    The yaw psi whose ``Rz(psi) @ r_down`` is closest (Frobenius norm) to ``rotation``; exact inverse
    of :func:`down_rotation` and well defined for tilted grippers unless flipped upside down.

    Args:
        rotation: [B, 3, 3].
        r_down: [3, 3].

    Returns:
        [B] radians in (-pi, pi].
    """
    rel = rotation @ r_down.T
    return torch.atan2(rel[:, 1, 0] - rel[:, 0, 1], rel[:, 0, 0] + rel[:, 1, 1])


@dataclass(frozen=True)
class _Joint:
    """One URDF joint. ``origin`` is [4, 4] parent-link-to-joint, ``axis`` a unit [3] in the joint frame."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    mimic: tuple[str, float, float] | None  # (master joint, multiplier, offset)


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    return np.array([float(v) for v in text.split()] if text else default, dtype=np.float64)


def _parse_urdf(urdf: str | bytes) -> tuple[str, list[_Joint]]:
    """Root link name and the joints ordered parents before children."""
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise ValueError(f"URDF text is not valid XML: {exc}") from exc
    joints: list[_Joint] = []
    for el in root.findall("joint"):  # direct children: <transmission> also has <joint> tags
        name, kind = el.get("name", ""), el.get("type", "")
        if kind not in _SUPPORTED:
            raise ValueError(f"joint {name!r} has type {kind!r}; supported types: {list(_SUPPORTED)}")
        origin_el, axis_el, limit_el, mimic_el = (el.find(tag) for tag in ("origin", "axis", "limit", "mimic"))
        origin = np.eye(4)
        if origin_el is not None:
            origin[:3, :3] = rpy_matrix(_floats(origin_el.get("rpy"), (0.0, 0.0, 0.0)))
            origin[:3, 3] = _floats(origin_el.get("xyz"), (0.0, 0.0, 0.0))
        axis = _floats(axis_el.get("xyz") if axis_el is not None else None, (1.0, 0.0, 0.0))  # URDF default
        if kind in _MOVABLE and np.linalg.norm(axis) < 1e-12:
            raise ValueError(f"joint {name!r} has a zero axis")
        lower, upper = -math.inf, math.inf
        if kind != "continuous" and limit_el is not None:
            lower, upper = float(limit_el.get("lower", "0")), float(limit_el.get("upper", "0"))
        mimic = None
        if mimic_el is not None:
            mimic = (mimic_el.get("joint", ""), float(mimic_el.get("multiplier", "1")), float(mimic_el.get("offset", "0")))
        joints.append(
            _Joint(
                name=name,
                kind=kind,
                parent=el.find("parent").get("link", ""),  # type: ignore[union-attr]
                child=el.find("child").get("link", ""),  # type: ignore[union-attr]
                origin=origin,
                axis=axis / max(np.linalg.norm(axis), 1e-300),
                lower=lower,
                upper=upper,
                mimic=mimic,
            )
        )
    children = {j.child for j in joints}
    roots = sorted({j.parent for j in joints} - children) or [root.find("link").get("name", "")]  # type: ignore[union-attr]
    if len(roots) != 1:
        raise ValueError(f"URDF must have exactly one root link, found {roots}")
    ordered: list[_Joint] = []
    frontier = [roots[0]]
    while frontier:
        link = frontier.pop(0)
        for j in joints:
            if j.parent == link:
                ordered.append(j)
                frontier.append(j.child)
    return roots[0], ordered


def _z_to_axis(axis: np.ndarray) -> np.ndarray:
    """A rotation A with ``A @ e_z = axis`` (axis a unit [3])."""
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(z, axis), float(z @ axis)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def _column_maps(step: np.ndarray) -> np.ndarray:
    """[12, 4] maps P, Q, R with columns(F Rz(q) step) = cos(q) P F + sin(q) Q F + R F.

    ``columns(F)`` is a frame's four columns (x, y, z axes and origin, top three rows) stacked as
    [4, 3]; right-multiplying by Rz(q) mixes only the x and y columns, so the product with the next
    constant transform is a fixed linear map of cos(q), sin(q) and the current columns.
    """
    t = step.T  # columns(F step) = t @ columns(F)
    zero = np.zeros(4)
    p = np.stack([t[:, 0], t[:, 1], zero, zero], axis=1)
    q = np.stack([-t[:, 1], t[:, 0], zero, zero], axis=1)
    r = np.stack([zero, zero, t[:, 2], t[:, 3]], axis=1)
    return np.concatenate([p, q, r])


def check_batch(q: Tensor, width: int, what: str) -> None:
    """Raise ValueError unless ``q`` is a finite floating-point [B, width] tensor (bad rows are named)."""
    if not isinstance(q, Tensor) or not q.is_floating_point():
        raise ValueError(f"{what} must be a floating-point torch tensor, got {type(q).__name__}")
    if q.dim() != 2 or q.shape[1] != width:
        raise ValueError(f"{what} must have shape [B, {width}], got {list(q.shape)}")
    bad = (~torch.isfinite(q)).any(dim=1)
    if bool(bad.any()):
        rows = torch.nonzero(bad).flatten().tolist()
        raise ValueError(f"{what} has non-finite values in rows {rows[:20]}{' ...' if len(rows) > 20 else ''}")


@dataclass(frozen=True)
class _Consts:
    """Constants of one dtype/device (see :class:`Kinematics`)."""

    chain_first: Tensor  # [4, 3]: columns (top three rows) of the transform up to the first joint
    chain_steps: Tensor  # [J, 12, 4]: column maps of the transforms after each joint
    r_down: Tensor  # [3, 3]
    base: Tensor  # [4, 4] world from root link
    gripper_open: Tensor  # [G]
    tree_origin: Tensor  # [N, 4, 4] parent link from joint, every joint
    tree_movable: Tensor  # [M] long: indices of the movable joints among all N
    tree_axis: Tensor  # [M, 3] movable joint axes
    tree_skew: Tensor  # [M, 3, 3] cross-product matrices of the axes
    tree_skew_sq: Tensor  # [M, 3, 3] their squares
    tree_revolute: Tensor  # [M] bool
    tree_source: Tensor  # [M] long: column of [q_arm, q_gripper] driving each movable joint
    tree_scale: Tensor  # [M] mimic multiplier (1 for driven joints)
    tree_offset: Tensor  # [M] mimic offset (0 for driven joints)


class Kinematics:
    """Forward kinematics, Jacobian and link poses of one robot in the world frame.

    Computations run in the dtype and on the device of their input (constants are cached per
    dtype/device); :attr:`lower`, :attr:`upper` and :attr:`home` are float64 CPU tensors.

    Attributes:
        spec: the robot.
        dof: number of arm joints J; every joint vector is ordered as ``spec.arm_joints``.
        link_names: every link of the URDF tree, root first (keys of :meth:`link_poses`).
        lower: [J] joint lower limits (``-inf`` for continuous joints).
        upper: [J] joint upper limits.
        home: [J] ``spec.home``.
    """

    def __init__(self, spec: RobotSpec, urdf: str | bytes) -> None:
        """Build the kinematics of ``spec`` from URDF text (use :meth:`from_spec` for the robot's own URDF).

        Raises:
            ValueError: the URDF is malformed, or ``spec`` names an ee link or joints the URDF does
                not have (the message lists the available ones), or the arm joints are not the
                revolute joints from the root to the ee link, base to tip, or home is outside the limits.
        """
        self.spec = spec
        root, joints = _parse_urdf(urdf)
        self.link_names: tuple[str, ...] = (root, *(j.child for j in joints))
        self.dof = len(spec.arm_joints)
        self._joints = joints
        self._parent = [self.link_names.index(j.parent) for j in joints]
        self._base = np.eye(4)
        self._base[:3, :3] = rpy_matrix((0.0, 0.0, spec.base_yaw))
        self._base[:3, 3] = spec.base_position
        self._r_down = rpy_matrix(spec.ee_down_rpy)
        self._chain_first, self._chain_steps = self._compile_chain(self._arm_path(root))
        self._drive = self._tree_drive()

        by_name = {j.name: j for j in joints}
        self.lower = torch.tensor([by_name[n].lower for n in spec.arm_joints], dtype=torch.float64)
        self.upper = torch.tensor([by_name[n].upper for n in spec.arm_joints], dtype=torch.float64)
        self.home = torch.tensor(spec.home, dtype=torch.float64)
        outside = [n for n, h, lo, hi in zip(spec.arm_joints, spec.home, self.lower, self.upper) if not lo <= h <= hi]
        if outside:
            raise ValueError(f"robot {spec.name!r}: home is outside the joint limits of {outside}")
        self._cache: dict[tuple[torch.dtype, torch.device], _Consts] = {}

    @classmethod
    def from_spec(cls, spec: RobotSpec, variant: RobotVariant | None = None) -> Kinematics:
        """Kinematics of ``spec``'s URDF with the morphology ``variant`` (e.g. a lengthened link) applied."""
        return cls(spec, load_urdf(spec, variant))

    def _arm_path(self, root: str) -> list[_Joint]:
        """Joints from the root to the ee link, checked against ``spec.arm_joints``."""
        spec = self.spec
        if spec.ee_link not in self.link_names:
            raise ValueError(f"robot {spec.name!r}: ee_link {spec.ee_link!r} not in URDF; links: {list(self.link_names)}")
        movable = [j.name for j in self._joints if j.kind in _MOVABLE]
        for name in (*spec.arm_joints, *spec.gripper_joints):
            if name not in movable:
                raise ValueError(f"robot {spec.name!r}: joint {name!r} is not a movable URDF joint; movable joints: {movable}")
        by_child = {j.child: j for j in self._joints}
        path, link = [], spec.ee_link
        while link != root:
            path.append(by_child[link])
            link = by_child[link].parent
        path.reverse()
        on_path = [j.name for j in path if j.kind in _MOVABLE]
        if tuple(on_path) != spec.arm_joints:
            raise ValueError(
                f"robot {spec.name!r}: arm_joints {list(spec.arm_joints)} must be the movable joints from "
                f"{root!r} to {spec.ee_link!r}, base to tip: {on_path}"
            )
        for j in path:
            if j.kind == "prismatic" or (j.kind in _MOVABLE and j.mimic is not None):
                raise ValueError(f"robot {spec.name!r}: arm joint {j.name!r} must be a revolute joint without <mimic>")
        return path

    def _compile_chain(self, path: list[_Joint]) -> tuple[np.ndarray, np.ndarray]:
        """World_T_ee = C0 Rz(q1) C1 ... Rz(qJ) CJ, each joint's axis alignment A_k (e_z -> axis)
        folded into C_{k-1} (A_k) and C_k (A_k^T). Returns C0's columns [4, 3] and the column maps
        [J, 12, 4] of C1..CJ (see :func:`_column_maps`)."""
        steps, acc = [], self._base
        for j in path:
            acc = acc @ j.origin
            if j.kind in _MOVABLE:
                align = np.eye(4)
                align[:3, :3] = _z_to_axis(j.axis)
                steps.append(acc @ align)
                acc = align.T
        tool = np.eye(4)
        tool[:3, 3] = self.spec.ee_offset  # the tool point in the ee link frame
        steps.append(acc @ tool)
        return steps[0][:3, :].T.copy(), np.stack([_column_maps(s) for s in steps[1:]])

    def _tree_drive(self) -> np.ndarray:
        """[M, 3] (column of [q_arm, q_gripper], multiplier, offset) for each movable joint in tree order."""
        spec = self.spec
        driven = {name: i for i, name in enumerate((*spec.arm_joints, *spec.gripper_joints))}
        rows = []
        for j in self._joints:
            if j.kind not in _MOVABLE:
                continue
            if j.name in driven:
                rows.append((driven[j.name], 1.0, 0.0))
            elif j.mimic is not None and j.mimic[0] in driven:
                rows.append((driven[j.mimic[0]], j.mimic[1], j.mimic[2]))
            else:
                raise ValueError(
                    f"robot {spec.name!r}: movable joint {j.name!r} is neither an arm or gripper joint of the "
                    f"spec nor a <mimic> of one; arm joints: {list(spec.arm_joints)}, gripper joints: "
                    f"{list(spec.gripper_joints)}"
                )
        return np.array(rows, dtype=np.float64).reshape(-1, 3)

    def _consts(self, like: Tensor) -> _Consts:
        """The constant tensors in the dtype and on the device of ``like`` (cached)."""
        key = (like.dtype, like.device)
        if key not in self._cache:
            movable = [i for i, j in enumerate(self._joints) if j.kind in _MOVABLE]
            axes = np.array([self._joints[i].axis for i in movable]).reshape(-1, 3)
            skew = np.zeros((len(movable), 3, 3))
            skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
            skew -= skew.transpose(0, 2, 1)

            def t(a: object) -> Tensor:
                return torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=like.dtype, device=like.device)

            def index(a: object, dtype: torch.dtype) -> Tensor:
                return torch.as_tensor(np.asarray(a), dtype=dtype, device=like.device)

            self._cache[key] = _Consts(
                chain_first=t(self._chain_first),
                chain_steps=t(self._chain_steps),
                r_down=t(self._r_down),
                base=t(self._base),
                gripper_open=t(self.spec.gripper_open),
                tree_origin=t(np.stack([j.origin for j in self._joints])),
                tree_movable=index(movable, torch.long),
                tree_axis=t(axes),
                tree_skew=t(skew),
                tree_skew_sq=t(skew @ skew),
                tree_revolute=index([self._joints[i].kind != "prismatic" for i in movable], torch.bool),
                tree_source=index(self._drive[:, 0].astype(np.int64), torch.long),
                tree_scale=t(self._drive[:, 1]),
                tree_offset=t(self._drive[:, 2]),
            )
        return self._cache[key]

    # ----------------------------------------------------------------- arm chain
    def chain(self, q: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Arm-chain kinematics in batch-last layout, without input checks (the IK inner loop).

        Args:
            q: [B, J] finite joint positions.

        Returns:
            ``rot`` [3, 3, B] (``rot[k]`` is the ee frame's k-th axis in world coordinates),
            ``pos`` [3, B] ee position, ``axes`` [J, 3, B] world joint axes and ``origins`` [J, 3, B]
            world points on them.
        """
        c = self._consts(q)
        qt = q.T
        cos, sin = torch.cos(qt), torch.sin(qt)
        batch = q.shape[0]
        cols = c.chain_first[:, :, None]  # [4, 3, 1]: frame columns x, y, z, origin
        axes, origins = [], []
        for k in range(self.dof):
            axes.append(cols[2].expand(3, batch))
            origins.append(cols[3].expand(3, batch))
            # columns(F Rz(q_k) C_k) = cos P F + sin Q F + R F: one matmul, two fused multiply-adds.
            pqr = (c.chain_steps[k] @ cols.reshape(4, -1)).reshape(3, 4, 3, -1)
            cols = torch.addcmul(torch.addcmul(pqr[2], pqr[0], cos[k]), pqr[1], sin[k])
        return cols[:3], cols[3], torch.stack(axes), torch.stack(origins)

    @staticmethod
    def chain_jacobian(pos: Tensor, axes: Tensor, origins: Tensor) -> Tensor:
        """Geometric Jacobian [6, J, B] (linear rows first) from :meth:`chain` outputs."""
        linear = torch.linalg.cross(axes, pos[None] - origins, dim=1)
        return torch.cat([linear, axes], dim=1).transpose(0, 1)

    def ee_pose(self, q: Tensor) -> Tensor:
        """World-frame end-effector pose.

        Args:
            q: [B, J] arm joint positions.

        Returns:
            [B, 4, 4] homogeneous transforms (world from the tool frame: ``spec.ee_link``'s frame
            moved to ``spec.ee_offset``).
        """
        check_batch(q, self.dof, "q")
        rot, pos, _, _ = self.chain(q)
        top = torch.cat([rot, pos[None]]).permute(2, 1, 0)  # [B, 3, 4]
        bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=q.dtype, device=q.device).expand(q.shape[0], 1, 4)
        return torch.cat([top, bottom], dim=1)

    def ee_xyzyaw(self, q: Tensor) -> Tensor:
        """End-effector position and yaw (see :func:`yaw_of_rotation`), the IK target space.

        Args:
            q: [B, J].

        Returns:
            [B, 4] (x, y, z, yaw): world metres and radians about world z from ``spec.ee_down_rpy``.
        """
        check_batch(q, self.dof, "q")
        rot, pos, _, _ = self.chain(q)
        yaw = yaw_of_rotation(rot.permute(2, 1, 0), self._consts(q).r_down)
        return torch.cat([pos.T, yaw[:, None]], dim=1)

    def jacobian(self, q: Tensor) -> Tensor:
        """World-frame geometric Jacobian of the ee point: rows (vx, vy, vz, wx, wy, wz).

        Args:
            q: [B, J].

        Returns:
            [B, 6, J].
        """
        check_batch(q, self.dof, "q")
        _, pos, axes, origins = self.chain(q)
        return self.chain_jacobian(pos, axes, origins).permute(2, 0, 1)

    def target_rotation(self, yaw: Tensor) -> Tensor:
        """[B, 3, 3] gripper-down orientation for yaw [B] (see :func:`down_rotation`)."""
        return down_rotation(yaw, self._consts(yaw).r_down)

    # ---------------------------------------------------------------------- tree
    def link_poses(self, q_arm: Tensor, q_gripper: Tensor | None = None) -> dict[str, Tensor]:
        """World-frame pose of every URDF link.

        Joints of the spec take the given values; other joints marked ``<mimic>`` of one follow it
        (``multiplier * master + offset``).

        Args:
            q_arm: [B, J] arm joint positions.
            q_gripper: [B, G] positions of ``spec.gripper_joints``; ``None`` means ``spec.gripper_open``.

        Returns:
            link name -> [B, 4, 4] world from link, for every name in :attr:`link_names`.
        """
        check_batch(q_arm, self.dof, "q_arm")
        c = self._consts(q_arm)
        batch, n_grip = q_arm.shape[0], len(self.spec.gripper_joints)
        if q_gripper is None:
            q_gripper = c.gripper_open.expand(batch, n_grip)
        else:
            check_batch(q_gripper, n_grip, "q_gripper")
            if q_gripper.shape[0] != batch:
                raise ValueError(f"q_gripper has {q_gripper.shape[0]} rows for {batch} rows of q_arm")
        values = torch.cat([q_arm, q_gripper.to(q_arm)], dim=1)[:, c.tree_source] * c.tree_scale + c.tree_offset
        zero = torch.zeros_like(values)
        angle = torch.where(c.tree_revolute, values, zero)
        shift = torch.where(c.tree_revolute, zero, values)
        # Rodrigues: R = I + sin(a) K + (1 - cos(a)) K^2 for the axis' cross-product matrix K.
        rotation = (
            torch.eye(3, dtype=q_arm.dtype, device=q_arm.device)
            + torch.sin(angle)[..., None, None] * c.tree_skew
            + (1.0 - torch.cos(angle))[..., None, None] * c.tree_skew_sq
        )
        motion = torch.cat([rotation, (shift[..., None] * c.tree_axis)[..., None]], dim=-1)  # [B, M, 3, 4]
        motion = torch.cat([motion, c.base[3].expand(batch, motion.shape[1], 1, 4)], dim=2)  # row (0, 0, 0, 1)
        local = c.tree_origin[c.tree_movable] @ motion  # [B, M, 4, 4]
        poses = [c.base.expand(batch, 4, 4)]
        m = 0
        for joint, parent, origin in zip(self._joints, self._parent, c.tree_origin):
            if joint.kind in _MOVABLE:
                origin, m = local[:, m], m + 1
            poses.append(poses[parent] @ origin)
        return dict(zip(self.link_names, poses))
