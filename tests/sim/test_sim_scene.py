"""The tabletop scene: the same world for every robot, a hand that can grasp, renders that match MuJoCo."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from rac_core.build import registered_spec  # noqa: E402
from rac_core.plugins import get_registry  # noqa: E402
from rac_core.robot.mujoco_model import robot_mjspec  # noqa: E402
from rac_core.sim.hand import COLLISION_GROUP  # noqa: E402
from rac_core.sim.render import SceneRenderer  # noqa: E402
from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW, ObjectConfig, PlatformConfig, SceneConfig, build_scene  # noqa: E402

ROBOTS = tuple(get_registry().names("robot"))  # every installed robot plugin
WORLD = SceneConfig(
    objects=[ObjectConfig(), ObjectConfig(shape="cylinder", size=(0.02, 0.025), rgba=(0.2, 0.7, 0.3, 1.0))],
    platform=PlatformConfig(),
    cameras=[FRONT_VIEW, SIDE_VIEW],
)


def world_of(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Everything in the model that is not the robot (or its pedestal), by name."""
    out = {}
    for name in ("table", "platform", "object0", "object1"):
        g = model.geom(name)
        out[name] = np.concatenate([g.size, model.geom_pos[g.id], model.geom_rgba[g.id], model.geom_friction[g.id]])
    for name in ("front", "side"):
        c = model.camera(name)
        out[name] = np.concatenate([model.cam_pos[c.id], model.cam_quat[c.id], model.cam_fovy[c.id : c.id + 1]])
    out["bodies"] = np.array([model.body("object0").mass[0], model.body("object1").mass[0]])
    return out


def test_every_robot_gets_the_same_table_objects_and_cameras() -> None:
    assert {"so101", "franka", "ur5"} <= set(ROBOTS)
    worlds = {}
    for name in ROBOTS:
        spec, _ = registered_spec(name)
        scene = build_scene(spec, WORLD)
        worlds[name] = world_of(scene.model)
        has_pedestal = any(scene.model.geom(i).name == "pedestal" for i in range(scene.model.ngeom))
        assert has_pedestal == (spec.base_position[2] > 1e-3), name  # only the raised SO-101 stands on one
    for name in ROBOTS[1:]:
        for key, value in worlds[ROBOTS[0]].items():
            np.testing.assert_array_equal(worlds[name][key], value, err_msg=f"{key} differs for {name}")


@pytest.mark.parametrize("robot", ["so101", "franka"])
def test_hand_collides_by_hidden_massless_pieces(robot: str) -> None:
    spec, _ = registered_spec(robot)
    scene = build_scene(spec)
    model = scene.model
    pieces = np.flatnonzero(model.geom_group == COLLISION_GROUP)
    assert len(pieces) > 10
    assert (model.geom_contype[pieces] > 0).all() and np.isin(pieces, scene.robot.geoms).all()
    assert mujoco.MjvOption().geomgroup[COLLISION_GROUP] == 0  # never drawn
    alone = robot_mjspec(spec).compile()
    for link, body in scene.robot.bodies.items():
        assert model.body_mass[body] == pytest.approx(alone.body(link).mass[0], abs=1e-12), link
    hand = model.body_parentid[scene.robot.bodies[spec.ee_link]]  # the link holding the tool point
    meshes = [g for g in np.flatnonzero(model.geom_bodyid == hand) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert all(model.geom_contype[g] == 0 or model.geom_group[g] == COLLISION_GROUP for g in meshes)


def test_grip_force_is_limited() -> None:
    spec, _ = registered_spec("franka")
    scene = build_scene(spec, SceneConfig(grip_force=12.0))
    ranges = scene.model.actuator_forcerange[scene.robot.gripper_actuators]
    np.testing.assert_allclose(ranges, [[-12.0, 12.0]] * len(ranges))


def test_a_robot_s_max_grip_force_caps_the_scene_s() -> None:
    spec, _ = registered_spec("z1")
    assert spec.max_grip_force is not None

    def limits(force: float) -> np.ndarray:
        scene = build_scene(spec, SceneConfig(grip_force=force))
        return np.abs(scene.model.actuator_forcerange[scene.robot.gripper_actuators])

    at_cap = limits(spec.max_grip_force)
    np.testing.assert_allclose(limits(3 * spec.max_grip_force), at_cap)  # asking for more gets the cap
    assert np.all(limits(0.5 * spec.max_grip_force) < at_cap)  # asking for less gets less
    with pytest.raises(ValueError, match="max_grip_force must be a positive number"):
        dataclasses.replace(spec, max_grip_force=0.0)


def random_states(robot: str, count: int, seed: int = 0) -> tuple[object, list[np.ndarray]]:
    spec, _ = registered_spec(robot)
    scene = build_scene(spec, SceneConfig(cameras=[FRONT_VIEW, SIDE_VIEW]))
    rng = np.random.default_rng(seed)
    home = np.asarray(spec.home)
    configs = []
    for _ in range(count):
        data = mujoco.MjData(scene.model)
        scene.robot.set_positions(data, home + rng.normal(0.0, 0.25, size=len(home)))
        data.qpos[scene.object_qpos[0] : scene.object_qpos[0] + 3] = [*rng.uniform(-0.06, 0.06, 2), 0.02]
        mujoco.mj_forward(scene.model, data)
        configs.append(data)
    return scene, configs


def segmentation_masks(scene, data: mujoco.MjData, scale: int) -> np.ndarray:
    """[V, H * scale, W * scale] visible robot pixels from MuJoCo's segmentation rendering."""
    model = scene.model
    height, width = scene.cameras[0].height * scale, scene.cameras[0].width * scale
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    renderer = mujoco.Renderer(model, height, width)
    renderer.enable_segmentation_rendering()
    robot = np.zeros(model.ngeom, dtype=bool)
    robot[scene.robot.geoms] = True
    masks = []
    for camera in scene.cameras:
        renderer.update_scene(data, camera.name)
        seg = renderer.render()
        masks.append((seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] >= 0) & robot[np.maximum(seg[..., 0], 0)])
    renderer.close()
    return np.stack(masks)


@pytest.mark.parametrize("robot", ["so101", "franka"])
def test_masks_equal_mujoco_segmentation(robot: str) -> None:
    scene, configs = random_states(robot, 6)
    plain, smooth = SceneRenderer(scene, supersample=1), SceneRenderer(scene, supersample=2)
    seen = 0
    for data in configs:
        truth = segmentation_masks(scene, data, 1)
        np.testing.assert_array_equal(plain.render(data).masks, truth)
        # Supersampled: a pixel is robot where at least half of its 2 x 2 samples are.
        fine = segmentation_masks(scene, data, 2)
        V, H, W = truth.shape
        pooled = fine.reshape(V, H, 2, W, 2).sum(axis=(2, 4)) >= 2
        np.testing.assert_array_equal(smooth.render(data).masks, pooled)
        seen += int(truth.sum())
    assert seen > 100  # the robot was in view
    plain.close()
    smooth.close()


def test_depth_equals_mujoco_depth() -> None:
    scene, (data, *_) = random_states("franka", 1)
    ours = SceneRenderer(scene, supersample=1).render(data, masks=False, depth=True).depth
    renderer = mujoco.Renderer(scene.model, scene.cameras[0].height, scene.cameras[0].width)
    renderer.enable_depth_rendering()
    for v, camera in enumerate(scene.cameras):
        renderer.update_scene(data, camera.name)
        np.testing.assert_allclose(ours[v], renderer.render(), rtol=1e-5)
    renderer.close()


def test_renderer_rejects_mixed_resolutions() -> None:
    spec, _ = registered_spec("ur5")
    scene = build_scene(spec, SceneConfig(cameras=[FRONT_VIEW, SIDE_VIEW.model_copy(update={"width": 32, "height": 24})]))
    with pytest.raises(ValueError, match="share one resolution"):
        SceneRenderer(scene)
