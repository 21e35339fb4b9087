"""A robot plugin that ships its own ROS description package: ``package://NAME/...`` mesh URIs resolve
to the folder ``NAME`` above the URDF, wherever the package is installed."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from rac_core.robot.arm import registered_spec
from rac_core.robot.kinematics import Kinematics
from rac_core.robot.mujoco_model import robot_scene
from rac_core.robot.spec import example_robot_data_dir
from rac_core.robot.urdf import load_urdf


def shipped_ur5(tmp_path: Path, package: str) -> Path:
    """The UR5 description copied as ``<tmp>/site/<package>/...`` with its mesh URIs in that package."""
    source = example_robot_data_dir() / "ur_description"
    target = tmp_path / "site" / package
    shutil.copytree(source / "meshes", target / "meshes")
    text = (source / "urdf" / "ur5_robot.urdf").read_text()
    (target / "urdf").mkdir(parents=True)
    urdf = target / "urdf" / "ur5_robot.urdf"
    urdf.write_text(text.replace("package://example-robot-data/robots/ur_description/", f"package://{package}/"))
    return urdf


def test_package_uris_resolve_inside_a_shipped_description(tmp_path: Path) -> None:
    spec = replace(registered_spec("ur5")[0], urdf=shipped_ur5(tmp_path, "my_ur5_description"))
    assert "package://" not in load_urdf(spec)
    assert str(tmp_path / "site" / "my_ur5_description" / "meshes") in load_urdf(spec)
    Kinematics.from_spec(spec)
    robot_scene(spec)  # MuJoCo compiles it with the shipped meshes


def test_an_unresolvable_package_names_the_uri_and_the_remedy(tmp_path: Path) -> None:
    urdf = shipped_ur5(tmp_path, "my_ur5_description")
    urdf.write_text(urdf.read_text().replace("package://my_ur5_description/", "package://elsewhere/"))
    spec = replace(registered_spec("ur5")[0], urdf=urdf)
    with pytest.raises(FileNotFoundError, match=r"package://elsewhere/.*no folder 'elsewhere' above the URDF"):
        load_urdf(spec)


def test_geometry_that_would_vanish_from_images_is_an_error(tmp_path: Path) -> None:
    """A link with a visual but no collision element, or a DAE collision mesh, is refused by name
    instead of rendering without it."""
    from rac_core.robot.urdf import mujoco_urdf

    urdf = shipped_ur5(tmp_path, "my_ur5_description")
    text = urdf.read_text()
    start = text.index("<collision>", text.index('<link name="forearm_link"'))
    end = text.index("</collision>", start) + len("</collision>")
    urdf.write_text(text[:start] + text[end:])
    spec = replace(registered_spec("ur5")[0], urdf=urdf)
    with pytest.raises(ValueError, match=r"links \['forearm_link'\] .* have <visual> but no <collision>"):
        mujoco_urdf(spec)
    dae = text.replace("collision/forearm.stl", "visual/forearm.dae")
    urdf.write_text(dae)
    with pytest.raises(ValueError, match=r"collision meshes MuJoCo cannot read \(forearm_link: forearm.dae\)"):
        mujoco_urdf(spec)
