"""The MuJoCo tabletop scene: table, objects, cameras, and any registered robot at its base placement.

Everything but the robot is the same for every robot: swapping the robot keeps the table, the objects
and the cameras identical, which is what zero-shot transfer between robots needs (a robot whose base
stands above the table gets a pedestal under it). The robot's hand is made able to grasp
(:mod:`rac_core.sim.hand`: finer collision geometry, a stronger gripper).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Annotated, Literal

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from pydantic import BaseModel, ConfigDict, Field, model_validator  # noqa: E402

from rac_core.camera import Camera  # noqa: E402
from rac_core.config import CameraConfig, CameraList  # noqa: E402
from rac_core.robot.mujoco_model import RobotHandles, RobotIds, attach_robot  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.variants import RobotVariant  # noqa: E402
from rac_core.sim.hand import refine_hand_collisions, set_grip  # noqa: E402
from rac_core.validation import Finite, PositiveFinite  # noqa: E402

__all__ = ["ObjectConfig", "PlatformConfig", "SceneConfig", "Scene", "build_scene", "grip_force", "ROBOT_GROUP", "FRONT_VIEW", "SIDE_VIEW"]

ROBOT_GROUP = 2  # MuJoCo geom group of robot geoms: hidden when rendering object-only goal images
TABLE_THICKNESS = 0.04
MAX_EXTENT = 2.0  # metres: no table, object or platform half-extent in a tabletop scene is larger

Colour = Annotated[float, Field(ge=0.0, le=1.0)]  # one RGBA channel
Extent = Annotated[float, Field(gt=0.0, le=MAX_EXTENT)]  # a half-extent or radius, metres
RGBA = tuple[Colour, Colour, Colour, Colour]


class ObjectConfig(BaseModel):
    """A free object on the table.

    Attributes:
        shape: ``box`` or ``cylinder``.
        size: box half-extents (x, y, z), or cylinder (radius, half-height); metres, each in (0, 2].
        rgba: colour, each channel in [0, 1].
        mass: kilograms (finite, positive).
        friction: sliding friction coefficient (finite, positive).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    shape: Literal["box", "cylinder"] = "box"
    size: tuple[Extent, ...] = (0.02, 0.02, 0.02)
    rgba: RGBA = (0.85, 0.2, 0.15, 1.0)
    mass: PositiveFinite = 0.1
    friction: PositiveFinite = 0.6

    @model_validator(mode="after")
    def _check_size(self) -> ObjectConfig:
        expected = 3 if self.shape == "box" else 2
        if len(self.size) != expected or min(self.size) <= 0:
            raise ValueError(f"a {self.shape} needs {expected} positive size values, got {self.size}")
        return self

    @property
    def half_height(self) -> float:
        return self.size[2] if self.shape == "box" else self.size[1]

    @property
    def radius(self) -> float:
        """Radius of the object's footprint (for spacing objects apart)."""
        return float(np.hypot(self.size[0], self.size[1])) if self.shape == "box" else self.size[0]


class PlatformConfig(BaseModel):
    """A static elevated platform (the pick-and-place target).

    Attributes:
        position: (x, y) centre on the table, metres (finite).
        size: half-extents (x, y, z), metres, each in (0, 2].
        rgba: colour, each channel in [0, 1].
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    position: tuple[Finite, Finite] = (0.05, 0.05)
    size: tuple[Extent, Extent, Extent] = (0.03, 0.03, 0.02)
    rgba: RGBA = (0.2, 0.35, 0.8, 1.0)


# The main view looks at the workspace from the front-right, facing the robot; the optional second
# view looks from the side.
FRONT_VIEW = CameraConfig(name="front", eye=(0.32, 0.22, 0.38), target=(-0.04, 0.0, 0.03), fovy_deg=55.0)
SIDE_VIEW = CameraConfig(name="side", eye=(0.0, 0.45, 0.45), target=(-0.02, 0.0, 0.02), fovy_deg=50.0)


def _default_cameras() -> list[CameraConfig]:
    return [FRONT_VIEW]


class SceneConfig(BaseModel):
    """The tabletop scene shared by every robot.

    Attributes:
        objects: 1-3 free objects.
        platform: optional static platform (pick-and-place).
        cameras: the static views (the first is the main view), names unique.
        table_size: (x, y) half-extents of the table top, metres, each in (0, 2].
        timestep: physics step, seconds. At 8 ms the arm tracks its targets and holds a grasped
            block as well as at 4 ms, for half the cost.
        shadows: render shadows (off by default: ~35x faster rendering).
        supersample: antialiasing, samples per pixel along each axis (1: none); see
            :mod:`rac_core.sim.render`.
        robot_friction: sliding friction coefficient of every robot geom (fingers included);
            finite, positive.
        grip_force: newtons the gripper squeezes with at most (see :mod:`rac_core.sim.hand`);
            finite, positive; a robot's own ``RobotSpec.max_grip_force`` caps it.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    objects: list[ObjectConfig] = Field(default_factory=lambda: [ObjectConfig()], min_length=1, max_length=3)
    platform: PlatformConfig | None = None
    cameras: CameraList = Field(default_factory=_default_cameras)
    table_size: tuple[Extent, Extent] = (0.5, 0.5)
    timestep: float = Field(0.008, gt=0, le=0.01)
    shadows: bool = False
    supersample: int = Field(2, ge=1, le=4)
    robot_friction: PositiveFinite = 1.0
    grip_force: PositiveFinite = 10.0


@dataclass
class Scene:
    """A compiled tabletop scene.

    Attributes:
        model: the compiled MuJoCo model.
        robot: the robot's ids in the model.
        handles: the robot's names.
        cameras: the views, in config order.
        object_bodies: [N] body ids of the free objects.
        object_qpos: [N] qpos address of each object's free joint.
        object_dof: [N] dof address of each object's free joint.
        config: the scene config.
    """

    model: mujoco.MjModel
    robot: RobotIds
    handles: RobotHandles
    cameras: list[Camera]
    object_bodies: np.ndarray
    object_qpos: np.ndarray
    object_dof: np.ndarray
    config: SceneConfig


def grip_force(robot: RobotSpec, config: SceneConfig) -> float:
    """Newtons ``robot``'s gripper squeezes with in a scene of ``config``: the scene's force, capped by
    the robot's own ``max_grip_force``."""
    return config.grip_force if robot.max_grip_force is None else min(config.grip_force, robot.max_grip_force)


def build_scene(robot: RobotSpec, config: SceneConfig | None = None, variant: RobotVariant | None = None) -> Scene:
    """Compile the tabletop scene with ``robot`` attached at its base placement."""
    config = config or SceneConfig()
    cameras = [c.to_camera() for c in config.cameras]
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise ValueError(f"scene camera names must be unique, got {names}")
    spec = mujoco.MjSpec()
    spec.option.timestep = config.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    world = spec.worldbody
    world.add_light(pos=[0.0, 0.0, 2.0], dir=[0.0, 0.0, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=config.shadows)
    world.add_light(pos=[0.8, 0.6, 1.2], dir=[-0.6, -0.4, -1.0], diffuse=[0.3, 0.3, 0.3], castshadow=False)
    sx, sy = config.table_size
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[sx, sy, TABLE_THICKNESS / 2],
        pos=[0.0, 0.0, -TABLE_THICKNESS / 2],
        rgba=[0.78, 0.72, 0.62, 1.0],
        friction=[0.5, 0.005, 0.0001],
    )
    if robot.base_position[2] > 1e-3:  # a robot mounted above the table stands on a pedestal
        bx, by, bz = robot.base_position
        world.add_geom(
            name="pedestal",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.045, bz / 2],
            pos=[bx, by, bz / 2],
            rgba=[0.35, 0.35, 0.38, 1.0],
        )
    if config.platform is not None:
        p = config.platform
        world.add_geom(
            name="platform",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(p.size),
            pos=[p.position[0], p.position[1], p.size[2]],
            rgba=list(p.rgba),
        )
    for i, obj in enumerate(config.objects):
        body = world.add_body(name=f"object{i}", pos=[0.3 + 0.1 * i, 0.4, obj.half_height])
        body.add_freejoint(name=f"object{i}")
        geom_type = mujoco.mjtGeom.mjGEOM_BOX if obj.shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
        body.add_geom(
            name=f"object{i}",
            type=geom_type,
            size=list(obj.size) + [0.0] * (3 - len(obj.size)),
            rgba=list(obj.rgba),
            mass=obj.mass,
            friction=[obj.friction, 0.005, 0.0001],
            condim=4,
        )
    for camera in cameras:
        camera.add_to_spec(world)
    handles = attach_robot(spec, robot, variant)
    for geom in spec.geoms:
        if geom.name.startswith(handles.prefix):
            geom.group = ROBOT_GROUP
            geom.friction = [config.robot_friction, 0.005, 0.0001]
    refine_hand_collisions(spec, handles)
    model = spec.compile()
    model.vis.quality.shadowsize = 4096 if config.shadows else 0
    model.vis.quality.offsamples = 0  # antialiasing is supersampling (cheaper in software rendering)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, config.supersample * max(c.width for c in cameras))
    model.vis.global_.offheight = max(model.vis.global_.offheight, config.supersample * max(c.height for c in cameras))
    bodies = np.array([model.body(f"object{i}").id for i in range(len(config.objects))])
    joints = [model.joint(f"object{i}") for i in range(len(config.objects))]
    qpos = np.array([j.qposadr[0] for j in joints])
    dof = np.array([j.dofadr[0] for j in joints])
    ids = handles.bind(model)
    set_grip(model, ids, robot, grip_force(robot, config))
    return Scene(model, ids, handles, cameras, bodies, qpos, dof, config)
