"""URDF loading: resolved mesh paths, clear errors, variants that lengthen links consistently."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from rac_core.build import registered_spec
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.urdf import load_urdf, mujoco_urdf, urdf_link_names  # noqa: E402
from rac_core.robot.variants import RobotVariant  # noqa: E402

ROBOTS = ("franka", "so101", "ur5")


def robot_spec(name: str) -> RobotSpec:
    return registered_spec(name)[0]


@pytest.mark.parametrize("name", ROBOTS)
def test_mesh_paths_are_absolute_and_exist(name: str) -> None:
    text = load_urdf(robot_spec(name))
    assert "package://" not in text
    meshes = [m.get("filename", "") for m in ET.fromstring(text).iter("mesh")]
    assert meshes, "every shipped robot has mesh geometry"
    for filename in meshes:
        assert Path(filename).is_absolute() and Path(filename).is_file(), filename


@pytest.mark.parametrize("name", ROBOTS)
def test_mujoco_urdf_has_no_visuals_and_compiles(name: str) -> None:
    spec = robot_spec(name)
    text = mujoco_urdf(spec)
    root = ET.fromstring(text)
    assert not list(root.iter("visual"))
    compiler = root.find("mujoco/compiler")
    assert compiler is not None and compiler.get("fusestatic") == "false"
    model = mujoco.MjSpec.from_string(text).compile()
    bodies = {model.body(i).name for i in range(model.nbody)}
    assert set(urdf_link_names(spec)) - {"world"} <= bodies  # every link stays a body


def test_missing_urdf_names_the_file(tmp_path: Path) -> None:
    spec = replace(robot_spec("ur5"), urdf=tmp_path / "nowhere.urdf")
    with pytest.raises(FileNotFoundError, match="nowhere.urdf"):
        load_urdf(spec)


def test_missing_mesh_names_the_mesh_and_the_urdf(tmp_path: Path) -> None:
    spec = robot_spec("ur5")
    text = Path(spec.urdf).read_text().replace("collision/forearm.stl", "collision/no_such_forearm.stl")
    broken = tmp_path / "broken.urdf"
    broken.write_text(text)
    with pytest.raises(FileNotFoundError, match=r"no_such_forearm\.stl.*broken\.urdf"):
        load_urdf(replace(spec, urdf=broken))


def test_unknown_package_is_reported(tmp_path: Path) -> None:
    spec = robot_spec("ur5")
    text = Path(spec.urdf).read_text().replace("package://example-robot-data/robots", "package://other_pkg", 1)
    odd = tmp_path / "odd.urdf"
    odd.write_text(text)
    with pytest.raises(FileNotFoundError, match="other_pkg"):
        load_urdf(replace(spec, urdf=odd))


def test_unknown_variant_link_lists_the_valid_links() -> None:
    with pytest.raises(ValueError, match=r"\['no_such_link'\].*valid links: .*forearm_link"):
        load_urdf(robot_spec("ur5"), RobotVariant(link_scale={"no_such_link": 1.2}))
    with pytest.raises(ValueError, match="no_such_link"):
        load_urdf(robot_spec("ur5"), RobotVariant(link_colours={"no_such_link": (1, 0, 0, 1)}))


def test_link_without_child_offset_cannot_be_lengthened() -> None:
    with pytest.raises(ValueError, match="tool0"):
        load_urdf(robot_spec("ur5"), RobotVariant(link_scale={"tool0": 1.5}))


@pytest.mark.parametrize(
    "kwargs",
    [{"colour": (1.0, 0.0, 0.0)}, {"colour": (1.5, 0.0, 0.0, 1.0)}, {"link_scale": {"a": 0.0}}, {"link_scale": {"a": float("nan")}}],
)
def test_variant_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        RobotVariant(**kwargs)


def test_variant_is_hashable_and_compares_by_value() -> None:
    a = RobotVariant(name="long", link_scale={"forearm_link": 1.2}, colour=(1, 0, 0, 1))
    b = RobotVariant(name="long", link_scale={"forearm_link": 1.2}, colour=(1.0, 0.0, 0.0, 1.0))
    assert a == b and hash(a) == hash(b)
    assert a.rgba("forearm_link") == (1.0, 0.0, 0.0, 1.0)


def _pin_poses(urdf: str, q: np.ndarray, frames: tuple[str, ...]) -> list[pin.SE3]:
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return [data.oMf[model.getFrameId(f)] for f in frames]


def test_lengthened_forearm_moves_the_tool_by_the_scaled_offset() -> None:
    """FK (pinocchio, independent of rac) from the variant URDF: the tool moves by (k - 1) times the
    forearm's child offset, expressed in the forearm frame, for any joint configuration."""
    spec, k = robot_spec("ur5"), 1.25
    base, long = load_urdf(spec), load_urdf(spec, RobotVariant(link_scale={"forearm_link": k}))
    offset = np.array([0.0, 0.0, 0.39225])  # wrist_1_joint origin in forearm_link
    rng = np.random.default_rng(0)
    for q in rng.uniform(-np.pi, np.pi, size=(20, 6)):
        forearm, tool = _pin_poses(base, q, ("forearm_link", "tool0"))
        forearm_long, tool_long = _pin_poses(long, q, ("forearm_link", "tool0"))
        np.testing.assert_allclose(forearm_long.homogeneous, forearm.homogeneous, atol=1e-12)  # upstream unchanged
        np.testing.assert_allclose(tool_long.translation - tool.translation, forearm.rotation @ ((k - 1) * offset), atol=1e-9)
        np.testing.assert_allclose(tool_long.rotation, tool.rotation, atol=1e-9)


def _link_vertices(model: mujoco.MjModel, link: str) -> np.ndarray:
    """All mesh vertices of ``link`` in its body frame."""
    out = []
    for g in np.flatnonzero(model.geom_bodyid == model.body(link).id):
        mesh = model.geom_dataid[g]
        vert = model.mesh_vert[model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, model.geom_quat[g])
        out.append(vert @ rotation.reshape(3, 3).T + model.geom_pos[g])
    return np.concatenate(out)


def test_lengthened_forearm_geometry_stretches_along_the_offset() -> None:
    spec, k = robot_spec("ur5"), 1.25
    base = mujoco.MjSpec.from_string(mujoco_urdf(spec)).compile()
    long = mujoco.MjSpec.from_string(mujoco_urdf(spec, RobotVariant(link_scale={"forearm_link": k}))).compile()
    v0, v1 = _link_vertices(base, "forearm_link"), _link_vertices(long, "forearm_link")
    np.testing.assert_allclose(v1.min(0), v0.min(0) * [1, 1, k], atol=1e-6)
    np.testing.assert_allclose(v1.max(0), v0.max(0) * [1, 1, k], atol=1e-6)
    # the wrist joint sits at the stretched position, so the geometry still meets it
    wrist = long.body("wrist_1_link").pos
    np.testing.assert_allclose(wrist, [0.0, 0.0, 0.39225 * k], atol=1e-9)
    # other links keep their geometry
    np.testing.assert_allclose(_link_vertices(long, "upper_arm_link"), _link_vertices(base, "upper_arm_link"), atol=1e-9)


def test_unfreeze_joints_make_fixed_fingers_revolute_everywhere() -> None:
    """example-robot-data freezes the Kinova's fingers as fixed joints; the spec's unfreeze_joints
    turns them revolute for kinematics and MuJoCo alike, within their URDF limits."""
    import mujoco

    from rac_core.robot.kinematics import Kinematics
    from rac_core.robot.urdf import mujoco_urdf

    spec, variant = registered_spec("kinova")
    stock = {j.get("name"): j.get("type") for j in ET.parse(spec.urdf).getroot().findall("joint")}
    assert spec.unfreeze_joints and all(stock[name] == "fixed" for name in spec.unfreeze_joints)
    for text in (load_urdf(spec, variant), mujoco_urdf(spec, variant)):
        types = {j.get("name"): j.get("type") for j in ET.fromstring(text).findall("joint")}
        assert all(types[name] == "revolute" for name in spec.unfreeze_joints)
    model = mujoco.MjModel.from_xml_string(mujoco_urdf(spec, variant))
    for name in spec.unfreeze_joints:
        np.testing.assert_allclose(model.joint(name).range, [0.0, 1.51])
    # the fingers move the fingertip links in the kinematics
    kin = Kinematics.from_spec(spec, variant)
    q = torch.tensor([spec.home], dtype=torch.float64)
    open_, closed = (kin.link_poses(q, torch.tensor([g], dtype=torch.float64)) for g in (spec.gripper_open, spec.gripper_closed))
    tip = "j2s6s200_link_finger_tip_1"
    assert float((open_[tip][0, :3, 3] - closed[tip][0, :3, 3]).norm()) > 0.03


@pytest.mark.parametrize(
    ("joint", "message"),
    [("no_such_joint", "no such joint"), ("j2s6s200_joint_1", "is 'continuous', not fixed"), ("j2s6s200_joint_end_effector", r"has axis \[0.0, 0.0, 0.0\]")],
)
def test_unfreeze_joints_errors_name_the_joint(joint: str, message: str) -> None:
    spec, _ = registered_spec("kinova")
    bad = replace(spec, unfreeze_joints=(joint,))
    with pytest.raises(ValueError, match=f"unfreeze_joints '{joint}': .*{message}"):
        load_urdf(bad)
