"""The robot's hand in the tabletop scene: collision geometry and grip strength for grasping.

Collisions
----------
MuJoCo collides a mesh by its convex hull. A hand whose finger and palm are one concave mesh (the
SO-101's fixed jaw hangs from the wrist body in one part) then has a hull that fills the space
between the fingers, and nothing can be grasped. For collisions only, the scene therefore replaces
every mesh of the hand (the links that move with the last arm joint, fingers included) by the
convex hulls of its pieces in a cubic grid of :data:`HAND_CELL`: each face goes to the cell of its
centroid, so a piece's hull hugs the surface to within about a cell. The original meshes keep being
rendered but stop colliding; the pieces live in :data:`COLLISION_GROUP`, which is never rendered,
and weigh nothing (link inertias come from the URDF). Primitive geoms (the Panda's finger boxes)
are kept as they are.

Grip
----
The robot models' position gains are sized for the arm (``kp = I omega^2`` with the finger's tiny
inertia): a Panda finger would squeeze with 0.2 N. :func:`set_grip` makes every actuated gripper
joint a position servo that saturates at a grip force: force limit ``F`` (``F L`` for a
revolute jaw, ``L`` its distance from the jaw axis to the tool point), reached when the finger is
held half its range from the command, critically damped for the joint's inertia so that the jaw
closes without ringing.
"""

from __future__ import annotations

import mujoco
import numpy as np

from rac_core.robot.mujoco_model import ROBOT_CONAFFINITY, ROBOT_CONTYPE, RobotHandles, RobotIds, robot_mjspec
from rac_core.robot.spec import RobotSpec

__all__ = ["COLLISION_GROUP", "HAND_CELL", "refine_hand_collisions", "set_grip"]

HAND_CELL = 0.012  # metres: below the ~1.5-3 cm gap between the SO-101's open jaws
COLLISION_GROUP = 3  # MuJoCo renders geom groups 0-2 by default
_MIN_THICKNESS = 5e-4  # metres: thinner pieces (flat patches) have no hull


def refine_hand_collisions(scene: mujoco.MjSpec, handles: RobotHandles, cell: float = HAND_CELL) -> int:
    """Split the hand's collision meshes in ``scene`` (a spec holding the robot of ``handles``).

    Returns:
        The number of collision pieces added.
    """
    robot = robot_mjspec(handles.robot, handles.variant, actuated=False).compile()
    last_joint = robot.joint(handles.robot.arm_joints[-1]).id
    hand = _subtree(robot, int(robot.jnt_bodyid[last_joint]))
    added = 0
    for g in range(robot.ngeom):
        if robot.geom_bodyid[g] not in hand or robot.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        body_name = robot.body(robot.geom_bodyid[g]).name
        original = scene.geom(handles.name(robot.geom(g).name))
        original.contype, original.conaffinity = 0, 0
        body = scene.body(handles.name(body_name))
        for i, piece in enumerate(_pieces(robot, g, cell)):
            mesh = scene.add_mesh(name=handles.name(f"{robot.geom(g).name}/hull{i}"))
            mesh.uservert = piece.reshape(-1).tolist()
            body.add_geom(
                name=handles.name(f"{robot.geom(g).name}/hull{i}"),
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=mesh.name,
                group=COLLISION_GROUP,
                contype=ROBOT_CONTYPE,
                conaffinity=ROBOT_CONAFFINITY,
                friction=list(original.friction),
                mass=0.0,
                rgba=[0.0, 0.0, 0.0, 0.0],
            )
            added += 1
    return added


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    """Body ids of ``root`` and all its descendants."""
    inside = {root}
    for b in range(root + 1, model.nbody):  # MuJoCo orders bodies parents first
        if model.body_parentid[b] in inside:
            inside.add(b)
    return inside


def _pieces(model: mujoco.MjModel, geom: int, cell: float) -> list[np.ndarray]:
    """Vertex sets ``[n, 3]`` (body frame) of a mesh geom's faces, grouped by the grid cell of their centroid."""
    mesh = model.geom_dataid[geom]
    start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    faces = model.mesh_face[model.mesh_faceadr[mesh] : model.mesh_faceadr[mesh] + model.mesh_facenum[mesh]]
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, model.geom_quat[geom])
    vertices = model.mesh_vert[start : start + count] @ rotation.reshape(3, 3).T + model.geom_pos[geom]
    keys = np.floor(vertices[faces].mean(axis=1) / cell).astype(np.int64)
    _, piece_of_face = np.unique(keys, axis=0, return_inverse=True)
    pieces = []
    for piece in range(piece_of_face.max() + 1):
        points = vertices[np.unique(faces[piece_of_face.reshape(-1) == piece])]
        if len(points) < 4:
            continue
        normal = np.linalg.svd(points - points.mean(axis=0))[2][-1]
        if np.ptp(points @ normal) > _MIN_THICKNESS:
            pieces.append(points)
    return pieces


def set_grip(model: mujoco.MjModel, ids: RobotIds, spec: RobotSpec, force: float) -> None:
    """Make the gripper actuators of ``model`` squeeze with up to ``force`` newtons (see the module docs)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_crb(model, data)
    dense = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, dense)
    ee = ids.bodies[spec.ee_link]
    tool = data.xpos[ee] + data.xmat[ee].reshape(3, 3) @ np.asarray(spec.ee_offset)
    span = np.abs(np.asarray(spec.gripper_closed) - np.asarray(spec.gripper_open))
    for actuator, index in zip(ids.gripper_actuators, ids.gripper_actuated):
        joint = model.actuator_trnid[actuator, 0]
        limit = force
        if model.jnt_type[joint] == mujoco.mjtJoint.mjJNT_HINGE:
            limit = force * float(np.linalg.norm(tool - data.xanchor[joint]))
        kp = 2.0 * limit / span[index]
        inertia = dense[model.jnt_dofadr[joint], model.jnt_dofadr[joint]]  # armature included
        model.actuator_gainprm[actuator, 0] = kp
        model.actuator_biasprm[actuator, 1:3] = [-kp, -2.0 * np.sqrt(kp * inertia)]
        model.actuator_forcelimited[actuator] = 1
        model.actuator_forcerange[actuator] = [-limit, limit]
