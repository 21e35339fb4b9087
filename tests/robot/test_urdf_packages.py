"""A robot plugin that ships its own ROS description package: ``package://NAME/...`` mesh URIs resolve
to the folder ``NAME`` above the URDF, wherever the package is installed."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rac_core.build import registered_spec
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


def forearm_geoms(spec) -> tuple[int, np.ndarray]:
    """Number of rendered geoms of the UR5 forearm and their world-frame bounding box [2, 3] at home."""
    import mujoco

    scene = robot_scene(spec)
    model, data = scene.model, mujoco.MjData(scene.model)
    mujoco.mj_forward(model, data)
    body = model.body(scene.handles.name("forearm_link")).id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    points = []
    for g in geoms:
        mesh = model.geom_dataid[g]
        local = model.mesh_vert[model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
        points.append(local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    points = np.concatenate(points) if points else np.zeros((0, 3))
    return len(geoms), np.stack([points.min(0), points.max(0)]) if len(points) else np.zeros((2, 3))


def test_dae_meshes_and_visual_only_links_render(tmp_path: Path) -> None:
    """A DAE collision mesh is converted (same shape as the UR5's STL of the link), and a link with only
    a DAE visual renders that visual instead of vanishing from images and masks."""
    urdf = shipped_ur5(tmp_path, "my_ur5_description")
    text = urdf.read_text()
    stock = replace(registered_spec("ur5")[0], urdf=urdf)
    count, box = forearm_geoms(stock)
    assert count == 1

    urdf.write_text(text.replace("collision/forearm.stl", "visual/forearm.dae"))
    dae_count, dae_box = forearm_geoms(stock)
    assert dae_count == 1
    np.testing.assert_allclose(dae_box, box, atol=0.005)  # the DAE's own unit scale is applied

    start = text.index("<collision>", text.index('<link name="forearm_link"'))
    end = text.index("</collision>", start) + len("</collision>")
    urdf.write_text(text[:start] + text[end:])
    visual_count, visual_box = forearm_geoms(stock)
    assert visual_count == 1
    np.testing.assert_allclose(visual_box, box, atol=0.005)


def test_an_unreadable_mesh_names_the_link_and_file(tmp_path: Path) -> None:
    from rac_core.robot.urdf import mujoco_urdf

    urdf = shipped_ur5(tmp_path, "my_ur5_description")
    broken = urdf.parent.parent / "meshes" / "ur5" / "visual" / "broken.dae"
    broken.write_text("<COLLADA>not a mesh")
    urdf.write_text(urdf.read_text().replace("collision/forearm.stl", "visual/broken.dae"))
    spec = replace(registered_spec("ur5")[0], urdf=urdf)
    with pytest.raises(ValueError, match=r"robot 'ur5', link 'forearm_link': cannot read mesh .*broken\.dae"):
        mujoco_urdf(spec)
