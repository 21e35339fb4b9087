"""MuJoCo model of a robot arm: compiled from its URDF, position-controlled, placed in a scene.

* :func:`robot_mjspec` — the robot alone (root link at the origin) as an ``mujoco.MjSpec``.
* :func:`attach_robot` — inserts the robot into a larger scene at ``spec.base_position`` /
  ``spec.base_yaw`` and returns :class:`RobotHandles` (names); :meth:`RobotHandles.bind` turns them
  into :class:`RobotIds` (ids and qpos addresses) once the scene is compiled.
* :func:`robot_scene` — floor + robot + cameras, for tests and mask rendering.

Control: one position actuator per arm joint and per gripper joint that is not a URDF ``mimic`` joint
(mimic joints follow their leader through the joint equality MuJoCo's URDF importer creates).
``ctrlrange`` is the joint range, the force limit is the URDF effort. Every robot body has gravity
compensation, so the gains only fight inertia: ``kp = I * omega**2`` and ``kv = 2 * I * omega``
(critically damped, ``omega`` = :data:`CONTROL_BANDWIDTH`) with ``I`` the joint-space inertia diagonal
at the home pose plus :data:`JOINT_ARMATURE`.

Contacts: robot geoms have ``contype=2, conaffinity=1``. They collide with ordinary geoms
(``contype=conaffinity=1``, MuJoCo's default) but not with each other, since the convex hulls MuJoCo
collides with overlap between non-adjacent links of these arms in ordinary poses.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from rac_core.camera import Camera  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.urdf import mujoco_urdf  # noqa: E402
from rac_core.robot.variants import DEFAULT_ROBOT_RGBA, RobotVariant  # noqa: E402

__all__ = [
    "CONTROL_BANDWIDTH",
    "JOINT_ARMATURE",
    "ROBOT_CONAFFINITY",
    "ROBOT_CONTYPE",
    "RobotHandles",
    "RobotIds",
    "RobotScene",
    "attach_robot",
    "robot_mjspec",
    "robot_scene",
]

CONTROL_BANDWIDTH = 2.0 * math.pi * 4.0  # rad/s: settles in ~0.2 s; omega * dt = 0.05 at a 2 ms step
JOINT_ARMATURE = 0.01  # minimum rotor inertia (kg m^2, or kg for prismatic joints): keeps light fingers stiff
ROBOT_CONTYPE = 2
ROBOT_CONAFFINITY = 1


def robot_mjspec(spec: RobotSpec, variant: RobotVariant | None = None, actuated: bool = True) -> mujoco.MjSpec:
    """The robot alone, root link at the origin: bodies named after URDF links, geoms ``"<link>/<i>"``,
    actuators (unless ``actuated`` is False) named after their joints, colours from ``variant``
    (grey by default).

    Raises:
        FileNotFoundError, ValueError: see :func:`rac_core.robot.urdf.mujoco_urdf`; also joints of
            ``spec`` missing from the URDF.
    """
    robot = _geometry_spec(spec, variant)
    if not actuated:
        return robot
    gains = _position_gains(spec, variant)
    for joint in _actuated_joints(spec, robot):
        kp, kv = gains[joint.name]
        actuator = robot.add_actuator(name=joint.name, target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=kp, kv=kv)
        if joint.range[0] < joint.range[1]:
            actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            actuator.ctrlrange = joint.range
    return robot


@dataclass(frozen=True)
class RobotIds:
    """Indices of one robot inside a compiled model.

    Attributes:
        arm_qpos: [J] qpos addresses of ``RobotSpec.arm_joints``.
        gripper_qpos: [G] qpos addresses of ``RobotSpec.gripper_joints``.
        arm_dof: [J] dof addresses of the arm joints.
        arm_actuators: [J] actuator ids driving the arm joints.
        gripper_actuators: [A] actuator ids driving the non-mimic gripper joints.
        gripper_actuated: [A] positions in the gripper vector that those actuators take.
        geoms: [N] ids of every robot geom, sorted.
        bodies: URDF link name -> body id.
    """

    arm_qpos: np.ndarray
    gripper_qpos: np.ndarray
    arm_dof: np.ndarray
    arm_actuators: np.ndarray
    gripper_actuators: np.ndarray
    gripper_actuated: np.ndarray
    geoms: np.ndarray
    bodies: dict[str, int]

    def set_positions(self, data: mujoco.MjData, q_arm: np.ndarray, q_gripper: np.ndarray | None = None) -> None:
        """Write joint positions ``q_arm`` [J] and ``q_gripper`` [G] into ``data.qpos``."""
        data.qpos[self.arm_qpos] = self._checked("q_arm", q_arm, len(self.arm_qpos))
        if q_gripper is not None:
            data.qpos[self.gripper_qpos] = self._checked("q_gripper", q_gripper, len(self.gripper_qpos))

    def set_targets(self, data: mujoco.MjData, q_arm: np.ndarray, q_gripper: np.ndarray | None = None) -> None:
        """Command position targets ``q_arm`` [J] and ``q_gripper`` [G] (mimic entries are ignored)."""
        data.ctrl[self.arm_actuators] = self._checked("q_arm", q_arm, len(self.arm_qpos))
        if q_gripper is not None:
            q = self._checked("q_gripper", q_gripper, len(self.gripper_qpos))
            data.ctrl[self.gripper_actuators] = q[self.gripper_actuated]

    def positions(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Current (q_arm [J], q_gripper [G])."""
        return data.qpos[self.arm_qpos].copy(), data.qpos[self.gripper_qpos].copy()

    @staticmethod
    def _checked(name: str, q: np.ndarray, n: int) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), got {q.shape}")
        if not np.isfinite(q).all():
            raise ValueError(f"{name} must be finite, got {q}")
        return q


@dataclass(frozen=True)
class RobotHandles:
    """Names of a robot's elements in a scene spec; valid before and after compiling.

    Attributes:
        robot: the robot's spec.
        variant: the variant it was built with, if any.
        prefix: prefix of every robot element name.
        links: URDF names of the links that are MuJoCo bodies.
        actuated_gripper_joints: URDF names of the gripper joints with an actuator (not mimic).
    """

    robot: RobotSpec
    variant: RobotVariant | None
    prefix: str
    links: tuple[str, ...]
    actuated_gripper_joints: tuple[str, ...]

    def name(self, urdf_name: str) -> str:
        """Scene name of a robot link, joint or actuator given its URDF name."""
        return self.prefix + urdf_name

    def bind(self, model: mujoco.MjModel) -> RobotIds:
        """Ids of this robot in ``model`` (a compiled scene containing it).

        Raises:
            ValueError: the model does not contain this robot under ``prefix``.
        """
        try:
            arm = [model.joint(self.name(j)) for j in self.robot.arm_joints]
            gripper = [model.joint(self.name(j)) for j in self.robot.gripper_joints]
            arm_act = [model.actuator(self.name(j)).id for j in self.robot.arm_joints]
            grip_act = [model.actuator(self.name(j)).id for j in self.actuated_gripper_joints]
            bodies = {link: model.body(self.name(link)).id for link in self.links}
        except KeyError as exc:
            raise ValueError(f"model has no robot {self.robot.name!r} with prefix {self.prefix!r}: {exc}") from exc
        body_ids = np.array(sorted(bodies.values()))
        return RobotIds(
            arm_qpos=np.array([j.qposadr[0] for j in arm], dtype=np.int64),
            gripper_qpos=np.array([j.qposadr[0] for j in gripper], dtype=np.int64),
            arm_dof=np.array([j.dofadr[0] for j in arm], dtype=np.int64),
            arm_actuators=np.array(arm_act, dtype=np.int64),
            gripper_actuators=np.array(grip_act, dtype=np.int64),
            gripper_actuated=np.array(
                [self.robot.gripper_joints.index(j) for j in self.actuated_gripper_joints], dtype=np.int64
            ),
            geoms=np.flatnonzero(np.isin(model.geom_bodyid, body_ids)),
            bodies=bodies,
        )


def attach_robot(
    scene: mujoco.MjSpec, spec: RobotSpec, variant: RobotVariant | None = None, prefix: str = "robot/"
) -> RobotHandles:
    """Insert the robot into ``scene`` at ``spec.base_position`` rotated by ``spec.base_yaw`` about z.

    Every robot element name is prefixed with ``prefix``. The scene keeps its own options; the
    robot's gains are stable with both the Euler and implicitfast integrators at a 2 ms step.
    """
    robot = robot_mjspec(spec, variant)
    links = tuple(body.name for body in robot.bodies if body.name != "world")
    actuated = tuple(a.name for a in robot.actuators if a.name in spec.gripper_joints)
    yaw = float(spec.base_yaw)
    frame = scene.worldbody.add_frame(
        pos=list(spec.base_position), quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    )
    scene.attach(robot, prefix=prefix, frame=frame)
    return RobotHandles(robot=spec, variant=variant, prefix=prefix, links=links, actuated_gripper_joints=actuated)


@dataclass(frozen=True)
class RobotScene:
    """A compiled floor + robot + cameras scene.

    Attributes:
        model: the compiled model (shadows off).
        handles: the robot's names.
        ids: the robot's ids in ``model``.
        cameras: the cameras, by name; MuJoCo cameras of the same names are in ``model``.
    """

    model: mujoco.MjModel
    handles: RobotHandles
    ids: RobotIds
    cameras: dict[str, Camera]


def robot_scene(
    spec: RobotSpec, cameras: Sequence[Camera] = (), variant: RobotVariant | None = None, prefix: str = "robot/"
) -> RobotScene:
    """Floor plane at z = 0, the robot at its base placement, a light and ``cameras``.

    Raises:
        ValueError: camera names repeat.
    """
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise ValueError(f"camera names must be unique, got {names}")
    scene = mujoco.MjSpec()
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    scene.worldbody.add_light(pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    scene.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3.0, 3.0, 0.1], rgba=[0.9, 0.9, 0.9, 1.0])
    for camera in cameras:
        camera.add_to_spec(scene.worldbody)
    handles = attach_robot(scene, spec, variant, prefix)
    model = scene.compile()
    model.vis.quality.shadowsize = 0
    width = max([c.width for c in cameras], default=0)
    height = max([c.height for c in cameras], default=0)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    return RobotScene(model=model, handles=handles, ids=handles.bind(model), cameras={c.name: c for c in cameras})


def _geometry_spec(spec: RobotSpec, variant: RobotVariant | None) -> mujoco.MjSpec:
    """The URDF as an MjSpec with named, coloured, robot-tagged geoms and gravity compensation."""
    robot = mujoco.MjSpec.from_string(mujoco_urdf(spec, variant))
    for body in robot.bodies:
        if body.name == "world":
            continue
        body.gravcomp = 1.0
        rgba = variant.rgba(body.name) if variant is not None else DEFAULT_ROBOT_RGBA
        for i, geom in enumerate(body.geoms):
            geom.name = f"{body.name}/{i}"
            geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
            geom.rgba = list(rgba)
    for joint in robot.joints:
        joint.armature = max(joint.armature, JOINT_ARMATURE)
    return robot


def _actuated_joints(spec: RobotSpec, robot: mujoco.MjSpec) -> list[mujoco.MjsJoint]:
    mimic = {eq.name1 for eq in robot.equalities if eq.type == mujoco.mjtEq.mjEQ_JOINT}
    names = [*spec.arm_joints, *(j for j in spec.gripper_joints if j not in mimic)]
    joints = {j.name: j for j in robot.joints}
    missing = [n for n in (*spec.arm_joints, *spec.gripper_joints) if n not in joints]
    if missing:
        raise ValueError(f"robot {spec.name!r}: joints {missing} are not in the URDF; it has {sorted(joints)}")
    return [joints[n] for n in names]


@functools.lru_cache(maxsize=32)
def _position_gains(spec: RobotSpec, variant: RobotVariant | None) -> dict[str, tuple[float, float]]:
    """(kp, kv) per actuated joint from the joint-space inertia at the home pose, gripper open."""
    robot = _geometry_spec(spec, variant)
    joints = _actuated_joints(spec, robot)
    model = robot.compile()
    data = mujoco.MjData(model)
    for name, q in zip((*spec.arm_joints, *spec.gripper_joints), (*spec.home, *spec.gripper_open)):
        data.qpos[model.joint(name).qposadr[0]] = q
    mujoco.mj_forward(model, data)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, inertia)
    gains = {}
    for joint in joints:
        dof = model.joint(joint.name).dofadr[0]
        i_eff = float(inertia[dof, dof])  # includes the armature
        gains[joint.name] = (i_eff * CONTROL_BANDWIDTH**2, 2.0 * i_eff * CONTROL_BANDWIDTH)
    return gains
