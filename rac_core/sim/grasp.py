"""Where an object sits in the robot's hand, measured once per environment in simulation.

Tool points differ between robots: the Panda's lies between its fingers, the SO-101's at the tip
of its fixed jaw, so "gripper at the object" means a different end-effector pose for each.
:func:`measure_grasp` finds out with the robot's own collision geometry instead of per-robot
constants: it slides the object along the closing axis through the open hand (gripper yaw 0, so
the fingers close along world x) to find where it fits on the way down, then closes the gripper on
it, records where it ends up and checks that it rises with the hand. The approach offset is then
moved as close to that as the free stretch allows, so that closing barely pushes the object. A
robot without a gripper, or whose gripper lifts nothing, is refused with :class:`GripperError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rac_core.robot.spec import RobotSpec
from rac_core.sim.env import TabletopEnv

__all__ = ["Grasp", "GripperError", "measure_grasp", "require_gripper"]

_SLIDE = np.arange(-0.08, 0.0805, 0.001)  # metres along the closing axis
_CLOSE_SECONDS = 1.0  # seconds to close (the Z1's damped jaw needs about 1 s) and, again, to lift
_CLEARANCE = 0.005  # metres kept from the fingers on the way down
_LIFT = 0.03  # metres the hand rises to check that the closed gripper holds the object


class GripperError(ValueError):
    """The robot has no gripper that can take the object: grasping tasks refuse it."""


def require_gripper(spec: RobotSpec) -> None:
    """Refuse a robot that cannot grasp: no gripper joints, or open and closed the same.

    Raises:
        GripperError: naming the robot and what is missing.
    """
    if not spec.gripper_joints:
        raise GripperError(
            f"robot {spec.name!r} has no gripper (its RobotSpec.gripper_joints is empty): pick-and-place needs "
            "fingers that close on the block; push with it instead"
        )
    if tuple(spec.gripper_open) == tuple(spec.gripper_closed):
        raise GripperError(
            f"robot {spec.name!r}: gripper_open and gripper_closed are the same ({list(spec.gripper_open)}), so its "
            "gripper never closes; pick-and-place needs fingers that close on the block"
        )


@dataclass(frozen=True)
class Grasp:
    """How one robot's hand takes one object off the table (gripper yaw 0, offsets along world x).

    Attributes:
        height: tool-point z of the grasp.
        approach: offset of the object's centre from the tool point on the way down: as close to
            ``hold`` as keeps the open hand clear of it.
        hold: offset of the object's centre from the tool point once the gripper has closed on it.
    """

    height: float
    approach: float
    hold: float

    def tool_xy(self, object_xy: np.ndarray, yaw: float, held: bool) -> np.ndarray:
        """Tool-point (x, y) ``[2]`` for an object centre at ``object_xy [2]`` and gripper ``yaw``."""
        offset = self.hold if held else self.approach
        return np.asarray(object_xy, dtype=np.float64) - offset * np.array([np.cos(yaw), np.sin(yaw)])


def measure_grasp(env: TabletopEnv, object_index: int = 0) -> Grasp:
    """Measure the grasp of object ``object_index`` by ``env``'s robot (the environment is not touched).

    The free stretches of the slide are tried longest first: the object is put in the middle of
    one, the gripper closes and the hand rises by :data:`_LIFT`; the first stretch whose object
    rises with the hand is the grasp. So a parallel gripper's gap between its fingers and a
    single-jaw gripper's stretch beside its fixed jaw (the moving jaw swings above the object when
    open) both work, and a stretch merely beside the hand does not.

    Raises:
        GripperError: the robot has no gripper (:func:`require_gripper`), or no free stretch leads
            to a hold that lifts the object.
    """
    require_gripper(env.spec)
    model, scene = env.model, env.scene
    obj = scene.config.objects[object_index]
    height = max(env.spec.workspace.low[2], obj.half_height)
    q = env.joints_for(np.array([0.0, 0.0, height, 0.0]))
    q_lift = env.joints_for(np.array([0.0, 0.0, height + _LIFT, 0.0]))
    tool = env.ik.ee_pose(q)
    data = mujoco.MjData(model)
    adr = scene.object_qpos[object_index]
    geom = model.body_geomadr[scene.object_bodies[object_index]]
    is_robot = np.zeros(model.ngeom, dtype=bool)
    is_robot[scene.robot.geoms] = True

    def place(offset: float) -> None:
        """Open hand at the tool pose, object at ``offset`` along x, the others far from the hand."""
        mujoco.mj_resetData(model, data)
        scene.robot.set_positions(data, q, env.motion.gripper_joints(0.0))
        for i, other in enumerate(scene.object_qpos):
            data.qpos[other : other + 7] = [0.4, 0.3 + 0.1 * i, scene.config.objects[i].half_height, 1.0, 0.0, 0.0, 0.0]
        data.qpos[adr : adr + 3] = [tool[0] + offset, tool[1], obj.half_height]
        mujoco.mj_forward(model, data)

    def touches_robot() -> bool:
        g1, g2 = data.contact.geom1, data.contact.geom2
        return bool(np.any(((g1 == geom) & is_robot[g2]) | ((g2 == geom) & is_robot[g1])))

    def run_for(seconds: float) -> None:
        mujoco.mj_step(model, data, nstep=round(seconds / model.opt.timestep))

    free = np.zeros(len(_SLIDE), dtype=bool)
    for k, offset in enumerate(_SLIDE):
        place(offset)
        free[k] = not touches_robot()
    lifted = []
    for start, stop in sorted(_runs(free), key=lambda r: r[0] - r[1]):
        low, high = _SLIDE[start], _SLIDE[stop - 1]
        place(float((low + high) / 2))
        scene.robot.set_targets(data, q, env.motion.gripper_joints(1.0))
        run_for(_CLOSE_SECONDS)
        hold = float(data.qpos[adr] - env.ik.ee_pose(data.qpos[scene.robot.arm_qpos])[0])
        scene.robot.set_targets(data, q_lift, env.motion.gripper_joints(1.0))
        run_for(_CLOSE_SECONDS)
        rise = float(data.qpos[adr + 2] - obj.half_height)
        if rise > _LIFT / 2:
            margin = min(_CLEARANCE, (high - low) / 2)
            return Grasp(height=float(height), approach=float(np.clip(hold, low + margin, high - margin)), hold=hold)
        lifted.append(f"{low:+.3f}..{high:+.3f} m: rose {rise * 1000:.0f} mm")
    raise GripperError(
        f"robot {env.spec.name!r} cannot lift object {object_index} ({obj.shape}, size {obj.size}): closing the gripper "
        f"with the object in each free stretch along world x at tool height {height:.3f} m and raising the hand "
        f"{_LIFT * 100:.0f} cm left it behind ({'; '.join(lifted) or 'no free stretch'}); check gripper_open / "
        "gripper_closed and that the fingers close along world x at yaw 0"
    )


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs of ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))
