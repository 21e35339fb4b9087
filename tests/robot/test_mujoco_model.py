"""MuJoCo robot models: compile, simulate stably under position control, track targets, compose into scenes."""

from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from rac_core.build import registered_spec
from rac_core.camera import Camera  # noqa: E402
from rac_core.robot.mujoco_model import RobotScene, attach_robot, robot_scene  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402
from rac_core.robot.variants import RobotVariant  # noqa: E402

ROBOTS = ("franka", "so101", "ur5")


def robot_spec(name: str) -> RobotSpec:
    return registered_spec(name)[0]


@pytest.fixture(scope="module", params=ROBOTS)
def scene(request: pytest.FixtureRequest) -> RobotScene:
    return robot_scene(robot_spec(request.param))


def _limits(scene: RobotScene, joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    ranges = np.array([scene.model.joint(scene.handles.name(j)).range for j in joints])
    return ranges[:, 0], ranges[:, 1]


def test_random_targets_for_one_second_without_warnings(scene: RobotScene) -> None:
    model, ids, spec = scene.model, scene.ids, scene.handles.robot
    data = mujoco.MjData(model)
    ids.set_positions(data, np.array(spec.home), np.array(spec.gripper_open) if spec.gripper_joints else None)
    lo, hi = _limits(scene, spec.arm_joints)
    gripper = _limits(scene, spec.gripper_joints) if spec.gripper_joints else None
    rng = np.random.default_rng(0)
    steps_per_target = round(0.1 / model.opt.timestep)
    for _ in range(10):  # 1 s: a new random target every 0.1 s
        ids.set_targets(data, rng.uniform(lo, hi), rng.uniform(*gripper) if gripper is not None else None)
        for _ in range(steps_per_target):
            mujoco.mj_step(model, data)
    assert data.time == pytest.approx(1.0)
    assert [int(w.number) for w in data.warning] == [0] * len(data.warning)
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()


def test_reaches_a_static_target(scene: RobotScene) -> None:
    model, ids, spec = scene.model, scene.ids, scene.handles.robot
    data = mujoco.MjData(model)
    lo, hi = _limits(scene, spec.arm_joints)
    home = np.array(spec.home)
    ids.set_positions(data, home, np.array(spec.gripper_open) if spec.gripper_joints else None)
    target = np.clip(home + 0.2 * np.where(np.arange(spec.dof) % 2 == 0, 1.0, -1.0), lo, hi)
    grip = np.array(spec.gripper_closed) if spec.gripper_joints else None
    ids.set_targets(data, target, grip)
    for _ in range(round(2.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    q_arm, q_gripper = ids.positions(data)
    np.testing.assert_allclose(q_arm, target, atol=5e-3)
    if grip is not None:
        np.testing.assert_allclose(q_gripper, grip, atol=5e-3)  # mimic fingers follow their leader
    assert np.abs(data.qvel).max() < 1e-2


def test_every_robot_geom_is_tagged(scene: RobotScene) -> None:
    model, ids = scene.model, scene.ids
    floor = model.geom("floor").id
    assert floor not in ids.geoms
    assert len(ids.geoms) == model.ngeom - 1
    assert all(model.geom(g).name.startswith(scene.handles.prefix) for g in ids.geoms)


def test_attach_places_two_robots_at_their_bases() -> None:
    ur5, franka = robot_spec("ur5"), robot_spec("franka")
    moved = replace(ur5, base_position=(0.3, 0.4, 0.05), base_yaw=math.pi / 2)
    scene = mujoco.MjSpec()
    scene.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    left = attach_robot(scene, moved, prefix="left/")
    right = attach_robot(scene, franka, prefix="right/")
    model = scene.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    left_ids, right_ids = left.bind(model), right.bind(model)
    assert set(left_ids.geoms).isdisjoint(right_ids.geoms)
    root = left_ids.bodies["base_link"]
    np.testing.assert_allclose(data.xpos[root], moved.base_position, atol=1e-12)
    np.testing.assert_allclose(data.xmat[root].reshape(3, 3)[:, 0], [0.0, 1.0, 0.0], atol=1e-12)  # x turned to +y
    np.testing.assert_allclose(data.xpos[right_ids.bodies["panda_link0"]], franka.base_position, atol=1e-12)
    with pytest.raises(ValueError, match="prefix 'missing/'"):
        replace(right, prefix="missing/").bind(model)


def test_bad_joint_vectors_are_rejected() -> None:
    scene = robot_scene(robot_spec("ur5"))
    data = mujoco.MjData(scene.model)
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        scene.ids.set_positions(data, np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        scene.ids.set_targets(data, np.array([0, 0, np.nan, 0, 0, 0]))


def test_variant_colours_show_in_the_render() -> None:
    spec = robot_spec("ur5")
    camera = Camera.look_at("front", (0.5, -0.9, 0.6), (-0.35, 0.0, 0.3), 50.0, 64, 48)
    red, silver = (0.9, 0.1, 0.1, 1.0), (0.8, 0.8, 0.85, 1.0)
    variant = RobotVariant(name="red", colour=red, link_colours={"forearm_link": silver})
    for v, expected in ((None, None), (variant, red)):
        scene = robot_scene(spec, [camera], variant=v)
        data = mujoco.MjData(scene.model)
        scene.ids.set_positions(data, np.array(spec.home))
        mujoco.mj_forward(scene.model, data)
        renderer = mujoco.Renderer(scene.model, 48, 64)
        renderer.update_scene(data, "front")
        rgb = renderer.render().astype(float)
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, "front")
        geom = renderer.render()[..., 0]
        renderer.close()
        forearm = np.isin(geom, np.flatnonzero(scene.model.geom_bodyid == scene.ids.bodies["forearm_link"]))
        rest = np.isin(geom, scene.ids.geoms) & ~forearm
        assert forearm.sum() > 20 and rest.sum() > 20
        body_rgb, forearm_rgb = rgb[rest].mean(0), rgb[forearm].mean(0)
        if expected is None:  # default grey
            assert np.ptp(body_rgb) < 10
        else:
            assert body_rgb[0] > 2 * body_rgb[1] and body_rgb[0] > 2 * body_rgb[2]
            assert np.ptp(forearm_rgb) < 0.2 * forearm_rgb.mean()  # silver, not red
