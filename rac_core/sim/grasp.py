"""Where an object sits in the robot's hand, measured once per environment in simulation.

Tool points differ between robots: the Panda's lies between its fingers, the SO-101's at the tip
of its fixed jaw, so "gripper at the object" means a different end-effector pose for each.
:func:`measure_grasp` finds out with the robot's own collision geometry instead of per-robot
constants: it slides the object along the closing axis through the open hand (gripper yaw 0, so
the fingers close along world x) to find the gap the object fits into on the way down, then
closes the gripper on it and records where it ends up. The approach offset is then moved as close
to that as the gap allows, so that closing barely pushes the object.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rac_core.sim.env import TabletopEnv

__all__ = ["Grasp", "measure_grasp"]

_SLIDE = np.arange(-0.08, 0.0805, 0.001)  # metres along the closing axis
_CLOSE_SECONDS = 0.4
_CLEARANCE = 0.005  # metres kept from the fingers on the way down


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

    Raises:
        ValueError: the object does not fit between the open fingers.
    """
    model, scene = env.model, env.scene
    obj = scene.config.objects[object_index]
    height = max(env.spec.workspace.low[2], obj.half_height)
    data = mujoco.MjData(model)
    q = env.joints_for(np.array([0.0, 0.0, height, 0.0]))
    scene.robot.set_positions(data, q, env.motion.gripper_joints(0.0))
    tool = env.ik.ee_pose(q)
    for i, adr in enumerate(scene.object_qpos):  # the others wait far from the hand
        data.qpos[adr : adr + 7] = [0.4, 0.3 + 0.1 * i, scene.config.objects[i].half_height, 1.0, 0.0, 0.0, 0.0]
    adr = scene.object_qpos[object_index]
    geom = model.body_geomadr[scene.object_bodies[object_index]]
    is_robot = np.zeros(model.ngeom, dtype=bool)
    is_robot[scene.robot.geoms] = True

    free = np.zeros(len(_SLIDE), dtype=bool)
    for k, s in enumerate(_SLIDE):
        data.qpos[adr : adr + 3] = [tool[0] + s, tool[1], obj.half_height]
        mujoco.mj_forward(model, data)
        g1, g2 = data.contact.geom1, data.contact.geom2
        free[k] = not np.any(((g1 == geom) & is_robot[g2]) | ((g2 == geom) & is_robot[g1]))
    runs = _runs(free)
    if not runs:
        raise ValueError(
            f"object {object_index} ({obj.shape}, size {obj.size}) does not fit between the open fingers of {env.spec.name!r}"
        )
    start, stop = max(runs, key=lambda r: r[1] - r[0])
    low, high = _SLIDE[start], _SLIDE[stop - 1]
    middle = float((low + high) / 2)

    data.qpos[adr : adr + 3] = [tool[0] + middle, tool[1], obj.half_height]
    data.qvel[:] = 0.0
    scene.robot.set_targets(data, q, env.motion.gripper_joints(1.0))
    mujoco.mj_forward(model, data)
    mujoco.mj_step(model, data, nstep=round(_CLOSE_SECONDS / model.opt.timestep))
    hold = float(data.qpos[adr] - env.ik.ee_pose(data.qpos[scene.robot.arm_qpos])[0])
    margin = min(_CLEARANCE, (high - low) / 2)
    return Grasp(height=float(height), approach=float(np.clip(hold, low + margin, high - margin)), hold=hold)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs of ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))
