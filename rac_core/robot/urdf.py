"""URDF text for a robot: package URIs resolved, mesh files checked, variant link scaling applied.

Two flavours of the same robot:

* :func:`load_urdf` — the full URDF (visual and collision elements kept) for kinematics libraries,
  which ignore geometry but need every link and joint.
* :func:`mujoco_urdf` — the URDF MuJoCo compiles: collision geometry is what MuJoCo renders and
  what the robot masks show, so ``<visual>`` elements are dropped, except on a link that has no
  collision element, whose visuals become its collision geometry; DAE meshes are converted to STL;
  the arm joints' ``<dynamics>`` (damping, friction) and the gripper joints' friction are
  dropped, since they are position-controlled; a ``<mujoco>`` compiler block keeps every link a separate body with absolute
  mesh paths.

Link lengthening (:attr:`RobotVariant.link_scale`), factor ``k`` for link ``L``:

* kinematics: the origin offset of every joint whose parent is ``L`` is multiplied by ``k``;
* geometry: let ``d`` be the unit direction of ``L``'s longest child-joint offset (in ``L``'s frame).
  Every visual/collision element of ``L`` is stretched by ``k`` along ``d`` about ``L``'s origin: its
  origin ``p`` moves to ``p + (k - 1)(p . d) d`` and its shape is scaled by ``k`` along the axis of its
  own frame closest to ``d`` (mesh ``scale``, box ``size``, cylinder ``length`` if that axis is the
  cylinder axis; spheres only move). The inertial origin moves the same way.

Limits: the stretch is exact when ``d`` is parallel to an axis of the element's frame (the UR5 forearm;
the SO-101 lower arm is 2 degrees off); otherwise the shape is stretched along the closest axis. The whole link
is stretched, so parts at its ends (motor housings) lengthen too, and a link without a child-joint
offset cannot be lengthened.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from rac_core.robot.meshes import render_mesh
from rac_core.robot.spec import RobotSpec, example_robot_data_dir
from rac_core.robot.variants import RobotVariant

__all__ = ["load_urdf", "mujoco_urdf", "rpy_matrix", "urdf_link_names"]

_ERD_PACKAGE = "package://example-robot-data/robots/"

# Keeps fixed-joint links as bodies (masks and kinematics address every URDF link) and lets the
# absolute mesh paths written by this module through unchanged.
_MUJOCO_COMPILER = {"strippath": "false", "fusestatic": "false", "discardvisual": "false", "balanceinertia": "true"}


def load_urdf(spec: RobotSpec, variant: RobotVariant | None = None) -> str:
    """URDF text of ``spec`` for kinematics, with mesh paths absolute and ``variant`` scaling applied.

    Raises:
        FileNotFoundError: the URDF or one of its mesh files does not exist (the message names it).
        ValueError: the URDF is not valid XML, or ``variant`` names links the URDF does not have
            (the message lists the valid links), or lengthens a link without a child-joint offset.
    """
    return ET.tostring(_parse(spec, variant), encoding="unicode")


def mujoco_urdf(spec: RobotSpec, variant: RobotVariant | None = None) -> str:
    """URDF text of ``spec`` ready for ``mujoco.MjSpec.from_string``: collision geometry as the
    rendered geometry (see the module docs), ``variant`` scaling applied, MuJoCo compiler block added.

    Raises:
        Same as :func:`load_urdf`.
    """
    root = _parse(spec, variant)
    _keep_rendered_geometry(root, spec)
    _drop_driven_dynamics(root, spec)
    for old in root.findall("mujoco"):
        root.remove(old)
    ET.SubElement(ET.SubElement(root, "mujoco"), "compiler", _MUJOCO_COMPILER)
    return ET.tostring(root, encoding="unicode")


def _keep_rendered_geometry(root: ET.Element, spec: RobotSpec) -> None:
    """Make each link's collision geometry what MuJoCo renders and the masks show.

    A link with a visual but no collision element gets its visuals as collision geometry (it would
    otherwise vanish from images and masks alike, and the mask contract could not notice); the other
    visuals are dropped. Meshes are converted to STL where MuJoCo cannot read them (DAE) and
    simplified where dense (:func:`rac_core.robot.meshes.render_mesh`).

    Raises:
        ValueError: a mesh cannot be read, naming the link and the file.
    """
    for link in root.iter("link"):
        visuals, collisions = link.findall("visual"), link.findall("collision")
        for visual in visuals:
            if collisions:
                link.remove(visual)
            else:
                visual.tag = "collision"
                for material in visual.findall("material"):
                    visual.remove(material)
        for element in link.findall("collision"):
            for mesh in element.iter("mesh"):
                try:
                    mesh.set("filename", str(render_mesh(Path(mesh.get("filename", "")))))
                except ValueError as exc:
                    raise ValueError(f"robot {spec.name!r}, link {link.get('name')!r}: {exc}") from None


def _drop_driven_dynamics(root: ET.Element, spec: RobotSpec) -> None:
    """Remove the arm joints' ``<dynamics>`` (damping, friction) and the gripper joints' friction.

    The simulated robot is position-controlled, as real arms and grippers are at this level: their
    joint controllers compensate the drive's own damping and friction. Kept in the model,
    example-robot-data's values for some arms (damping 2-10 N m s/rad, friction 1 N m) are far beyond
    what the servo's gains are tuned for: the end effector missed its targets by about 1 cm, and the
    Z1's jaw (friction 1 N m) closed 0.17 of its 0.8 rad in 2 s. Gripper damping stays: without
    its 0.3 N s/m the Panda's fingers knocked the block away as they closed (scripted pick-and-place
    10/10 -> 0/10).
    """
    arm, gripper = set(spec.arm_joints), set(spec.gripper_joints)
    for joint in root.iter("joint"):
        if joint.get("name") in arm:
            for dynamics in joint.findall("dynamics"):
                joint.remove(dynamics)
        elif joint.get("name") in gripper:
            for dynamics in joint.findall("dynamics"):
                dynamics.attrib.pop("friction", None)


def urdf_link_names(spec: RobotSpec) -> tuple[str, ...]:
    """Names of all links of the URDF of ``spec``, in file order."""
    return tuple(link.get("name", "") for link in _read(spec).iter("link"))


def _read(spec: RobotSpec) -> ET.Element:
    path = spec.resolve_urdf()
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"robot {spec.name!r}: URDF {path} is not valid XML: {exc}") from exc


def _parse(spec: RobotSpec, variant: RobotVariant | None) -> ET.Element:
    root = _read(spec)
    path = Path(spec.urdf)
    for mesh in root.iter("mesh"):
        resolved = _resolve_uri(mesh.get("filename", ""), path)
        if not resolved.is_file():
            raise FileNotFoundError(f"robot {spec.name!r}: mesh {resolved} referenced by URDF {path} not found")
        mesh.set("filename", str(resolved))
    _unfreeze(root, spec)
    if variant is not None:
        _check_variant_links(root, spec, variant)
        for link, factor in variant.link_scale.items():
            _lengthen_link(root, link, factor)
    return root


def _unfreeze(root: ET.Element, spec: RobotSpec) -> None:
    """Make the fixed joints named by ``spec.unfreeze_joints`` revolute (see :class:`RobotSpec`).

    Raises:
        ValueError: a named joint is missing, not fixed, or lacks a non-zero ``<axis>`` or a
            ``<limit>`` with ``lower < upper`` (the message names the joint and what it has).
    """
    joints = {joint.get("name"): joint for joint in root.findall("joint")}  # not <transmission>'s <joint>
    for name in spec.unfreeze_joints:
        joint = joints.get(name)
        where = f"robot {spec.name!r}, unfreeze_joints {name!r}"
        if joint is None:
            raise ValueError(f"{where}: no such joint in {spec.urdf}")
        if joint.get("type") != "fixed":
            raise ValueError(f"{where}: the joint is {joint.get('type')!r}, not fixed")
        axis, limit = joint.find("axis"), joint.find("limit")
        try:
            xyz = _floats(axis.get("xyz") if axis is not None else None, (0.0, 0.0, 0.0)).tolist()
            bounds = [float(limit.get(k, "nan")) if limit is not None else math.nan for k in ("lower", "upper")]
        except ValueError:
            xyz, bounds = [0.0], [math.nan, math.nan]
        if not any(xyz) or not bounds[0] < bounds[1]:
            raise ValueError(
                f"{where}: a fixed joint becomes revolute about its <axis> within its <limit>, so it needs a non-zero "
                f"axis and lower < upper; it has axis {xyz} and limits {bounds}"
            )
        joint.set("type", "revolute")


def _resolve_uri(uri: str, urdf_path: Path) -> Path:
    """A mesh URI as a path: example-robot-data's package, another ``package://NAME/...`` found as a
    folder ``NAME`` above the URDF (a ROS description package shipped whole, e.g. as a plugin's
    package data), ``file://`` or a path relative to the URDF."""
    if uri.startswith(_ERD_PACKAGE):
        return example_robot_data_dir() / uri[len(_ERD_PACKAGE) :]
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://") :].partition("/")
        root = next((p for p in Path(urdf_path).resolve().parents if p.name == package), None)
        if root is None:
            raise FileNotFoundError(
                f"URDF {urdf_path}: cannot resolve mesh {uri!r}: no folder {package!r} above the URDF; ship the "
                f"description package whole (its folder named {package!r}), or use {_ERD_PACKAGE} URIs or paths "
                "relative to the URDF"
            )
        return root / rest
    local = Path(uri.removeprefix("file://"))
    return local if local.is_absolute() else urdf_path.parent / local


def _check_variant_links(root: ET.Element, spec: RobotSpec, variant: RobotVariant) -> None:
    valid = [link.get("name", "") for link in root.iter("link")]
    unknown = sorted((set(variant.link_scale) | set(variant.link_colours)) - set(valid))
    if unknown:
        raise ValueError(
            f"variant {variant.name!r} names links {unknown} that robot {spec.name!r} does not have; "
            f"valid links: {valid}"
        )


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    return np.array([float(v) for v in text.split()] if text else default, dtype=np.float64)


def _format(values: np.ndarray) -> str:
    return " ".join(f"{v:.12g}" for v in values)


def rpy_matrix(rpy: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """[3, 3] rotation of URDF fixed-axis roll-pitch-yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    (cr, cp, cy), (sr, sp, sy) = np.cos(rpy), np.sin(rpy)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _parent_link(joint: ET.Element) -> str | None:
    parent = joint.find("parent")
    return None if parent is None else parent.get("link")


def _lengthen_link(root: ET.Element, link_name: str, factor: float) -> None:
    children = [j for j in root.iter("joint") if _parent_link(j) == link_name]
    origins = [j.find("origin") for j in children]
    offsets = [_floats(o.get("xyz") if o is not None else None, (0.0, 0.0, 0.0)) for o in origins]
    lengths = [float(np.linalg.norm(o)) for o in offsets]
    if not lengths or max(lengths) < 1e-9:
        raise ValueError(f"link {link_name!r} has no child joint offset to lengthen")
    direction = offsets[int(np.argmax(lengths))] / max(lengths)
    for origin, offset in zip(origins, offsets):
        if origin is not None:
            origin.set("xyz", _format(offset * factor))

    link = next(link for link in root.iter("link") if link.get("name") == link_name)
    for element in [*link.findall("visual"), *link.findall("collision"), *link.findall("inertial")]:
        origin = element.find("origin")
        if origin is None:
            origin = ET.SubElement(element, "origin")
        position = _floats(origin.get("xyz"), (0.0, 0.0, 0.0))
        rpy = _floats(origin.get("rpy"), (0.0, 0.0, 0.0))
        origin.set("xyz", _format(position + (factor - 1.0) * float(position @ direction) * direction))
        geometry = element.find("geometry")
        if geometry is not None:
            axis = int(np.argmax(np.abs(rpy_matrix(rpy).T @ direction)))
            _stretch_shape(geometry, axis, factor)


def _stretch_shape(geometry: ET.Element, axis: int, factor: float) -> None:
    """Scale a URDF shape by ``factor`` along ``axis`` of its own frame, where the shape allows it."""
    mesh, box, cylinder = geometry.find("mesh"), geometry.find("box"), geometry.find("cylinder")
    if mesh is not None:
        scale = _floats(mesh.get("scale"), (1.0, 1.0, 1.0))
        scale[axis] *= factor
        mesh.set("scale", _format(scale))
    elif box is not None:
        size = _floats(box.get("size"), (0.0, 0.0, 0.0))
        size[axis] *= factor
        box.set("size", _format(size))
    elif cylinder is not None and axis == 2:
        cylinder.set("length", f"{float(cylinder.get('length', '0')) * factor:.12g}")
