"""Robot masks: batched torch splatting against MuJoCo segmentation, and depth-based occlusion refinement."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from rac_core.build import registered_spec
from rac_core.camera import Camera  # noqa: E402
from rac_core.robot.kinematics import Kinematics  # noqa: E402
from rac_core.robot.mask_renderer import TorchMaskRenderer  # noqa: E402
from rac_core.robot.masks import MujocoMaskRenderer, refine_mask_with_depth  # noqa: E402
from rac_core.robot.mujoco_model import attach_robot, robot_scene  # noqa: E402
from rac_core.robot.spec import RobotSpec, Workspace  # noqa: E402

N_CONFIGS = 200
# Camera distance from the workspace per robot, and renderer options. MuJoCo's segmentation takes one
# sample per pixel (at its centre), so the torch masks are drawn that way too (``supersample=1``; the
# data renderer's 2 x 2 rule is tested in test_raster.py). The SO-101 is small and viewed from nearer.
RIGS = {"franka": (1.0, {"supersample": 1}), "ur5": (1.0, {"supersample": 1}), "so101": (0.6, {"supersample": 1})}


def robot_spec(name: str) -> RobotSpec:
    return registered_spec(name)[0]


def cameras(distance: float, width: int = 64, height: int = 48) -> list[Camera]:
    """A front view (from +x) and a side view (from -y), both 25 degrees above the workspace."""
    target = np.array([-0.1, 0.0, 0.1])
    up, out = np.sin(0.45) * distance, np.cos(0.45) * distance
    front = Camera.look_at("front", tuple(target + [out, 0.0, up]), tuple(target), 50.0, width, height)
    side = Camera.look_at("side", tuple(target + [0.0, -out, up]), tuple(target), 50.0, width, height)
    return [front, side]


def random_configurations(spec: RobotSpec, kinematics: Kinematics, n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor | None]:
    """[n, J] arm positions uniform within the joint limits, [n, G] grippers between closed and open."""
    g = torch.Generator().manual_seed(seed)
    q = kinematics.lower + torch.rand(n, spec.dof, generator=g, dtype=torch.float64) * (kinematics.upper - kinematics.lower)
    if not spec.gripper_joints:
        return q, None
    closed, opened = torch.tensor(spec.gripper_closed, dtype=torch.float64), torch.tensor(spec.gripper_open, dtype=torch.float64)
    return q, closed + torch.rand(n, 1, generator=g, dtype=torch.float64) * (opened - closed)


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-mask IoU of [..., H, W] bool arrays (1 where both are empty)."""
    inter, union = (a & b).sum((-2, -1)), (a | b).sum((-2, -1))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


@dataclass
class Reference:
    spec: RobotSpec
    cameras: list[Camera]
    options: dict
    q: torch.Tensor
    q_gripper: torch.Tensor | None
    masks: np.ndarray  # [N, V, H, W] MuJoCo robot-only segmentation


@pytest.fixture(scope="module", params=list(RIGS))
def reference(request: pytest.FixtureRequest) -> Reference:
    spec = robot_spec(request.param)
    distance, options = RIGS[request.param]
    views = cameras(distance)
    scene = robot_scene(spec, views)
    q, q_gripper = random_configurations(spec, Kinematics.from_spec(spec), N_CONFIGS)
    renderer = MujocoMaskRenderer(scene.model, scene.ids, views)
    masks = renderer.render(q.numpy(), None if q_gripper is None else q_gripper.numpy())
    renderer.close()
    return Reference(spec, views, options, q, q_gripper, masks)


def test_torch_masks_match_mujoco_segmentation(reference: Reference) -> None:
    renderer = TorchMaskRenderer(reference.spec, reference.cameras, **reference.options)
    masks = renderer.render_joints(reference.q.float(), None if reference.q_gripper is None else reference.q_gripper.float())
    assert masks.shape == reference.masks.shape and masks.dtype == torch.bool
    assert reference.masks.sum((-2, -1)).min() > 0, "every configuration shows some robot in both views"
    scores = iou(masks.numpy(), reference.masks)  # [N, V]
    for v, camera in enumerate(reference.cameras):
        assert scores[:, v].mean() >= 0.9, f"{reference.spec.name} {camera.name}: mean IoU {scores[:, v].mean():.3f}"
        assert np.percentile(scores[:, v], 5) >= 0.75, f"{reference.spec.name} {camera.name}: 5th percentile IoU"


def test_mujoco_link_poses_give_the_same_masks() -> None:
    """The renderer's link frames are MuJoCo's body frames: poses read from MuJoCo and from Kinematics agree."""
    spec = robot_spec("franka")
    views = cameras(1.0)
    scene = robot_scene(spec, views)
    kinematics = Kinematics.from_spec(spec)
    q, q_gripper = random_configurations(spec, kinematics, 20, seed=3)
    assert q_gripper is not None
    data = mujoco.MjData(scene.model)
    poses = {link: torch.zeros(20, 4, 4, dtype=torch.float64) for link in scene.ids.bodies}
    for b in range(20):
        scene.ids.set_positions(data, q[b].numpy(), q_gripper[b].numpy())
        mujoco.mj_kinematics(scene.model, data)
        for link, body in scene.ids.bodies.items():
            poses[link][b, :3, :3] = torch.from_numpy(data.xmat[body].reshape(3, 3))
            poses[link][b, :3, 3] = torch.from_numpy(data.xpos[body])
            poses[link][b, 3, 3] = 1.0
    renderer = TorchMaskRenderer(spec, views)
    from_mujoco, from_kinematics = renderer.render(poses), renderer.render_joints(q, q_gripper)
    assert (from_mujoco != from_kinematics).sum() <= 5  # float32 rounding at cell edges


def test_half_precision_masks_agree_with_float32() -> None:
    spec = robot_spec("ur5")
    views = cameras(1.0)
    q, _ = random_configurations(spec, Kinematics.from_spec(spec), 50, seed=1)
    reference = TorchMaskRenderer(spec, views).render_joints(q).numpy()
    for dtype in (torch.float16, torch.bfloat16):
        masks, depth = TorchMaskRenderer(spec, views, dtype=dtype).render_joints(q, return_depth=True)
        assert depth.dtype == dtype
        assert iou(masks.numpy(), reference).mean() >= 0.9, dtype


def test_depth_is_the_nearest_robot_surface() -> None:
    """Depth is the nearest robot surface over a pixel's samples: never behind MuJoCo's surface depth at
    the pixel centre, a little in front of it on slanted surfaces (MuJoCo's meshes as they are: the
    simplified ones stray by up to the tolerance as well)."""
    spec = robot_spec("ur5")
    views = cameras(1.0)
    scene = robot_scene(spec, views)
    kinematics = Kinematics.from_spec(spec)
    q, _ = random_configurations(spec, kinematics, 10, seed=2)
    masks, depth = TorchMaskRenderer(spec, views, tolerance_px=0).render_joints(q, return_depth=True)
    assert torch.isinf(depth[~masks]).all() and torch.isfinite(depth[masks]).all()
    mujoco_renderer = MujocoMaskRenderer(scene.model, scene.ids, views)
    data = mujoco.MjData(scene.model)
    errors = []
    for b in range(10):
        scene.ids.set_positions(data, q[b].numpy())
        mujoco.mj_forward(scene.model, data)
        for v, truth in enumerate(mujoco_renderer.depths(data, robot_only=True)):
            both = masks[b, v].numpy() & np.isfinite(truth)
            errors.append(depth[b, v].numpy()[both] - truth[both])
    mujoco_renderer.close()
    error = np.concatenate(errors)
    assert np.percentile(error, 99) < 0.005
    assert np.median(np.abs(error)) < 0.025


def _occluded_scene(spec: RobotSpec, camera: Camera, fraction: float) -> tuple:
    """Floor, robot, camera, and a box on the line from the camera to the robot's upper arm."""
    kinematics = Kinematics.from_spec(spec)
    elbow = kinematics.link_poses(torch.tensor([spec.home], dtype=torch.float64))["forearm_link"][0, :3, 3].numpy()
    centre = camera.center + fraction * (elbow - camera.center)
    scene = mujoco.MjSpec()
    scene.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1])
    scene.worldbody.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.08, 0.08, 0.08], pos=centre.tolist())
    camera.add_to_spec(scene.worldbody)
    handles = attach_robot(scene, spec)
    model = scene.compile()
    model.vis.quality.shadowsize = 0
    return model, handles.bind(model)


def test_depth_refinement_removes_occluded_robot_pixels() -> None:
    spec = robot_spec("ur5")
    camera = cameras(1.0, 128, 96)[0]
    model, ids = _occluded_scene(spec, camera, fraction=0.6)
    mujoco_renderer = MujocoMaskRenderer(model, ids, [camera])
    torch_renderer = TorchMaskRenderer(spec, [camera])
    data = mujoco.MjData(model)
    home = torch.tensor([spec.home], dtype=torch.float64)
    ids.set_positions(data, home[0].numpy())
    mujoco.mj_forward(model, data)
    silhouette, = mujoco_renderer.masks(data, robot_only=True)
    visible, = mujoco_renderer.masks(data, robot_only=False)
    observed, = mujoco_renderer.depths(data)
    assert visible.sum() < 0.8 * silhouette.sum(), "the box hides a good part of the robot"

    # exact inputs: MuJoCo's own robot-only depth recovers MuJoCo's visible robot pixels
    robot_depth, = mujoco_renderer.depths(data, robot_only=True)
    exact = refine_mask_with_depth(silhouette, robot_depth, observed)
    assert isinstance(exact, np.ndarray) and iou(exact, visible) > 0.98

    # planning inputs: the torch mask and depth from joint positions
    mask, depth = torch_renderer.render_joints(home, return_depth=True)
    refined = refine_mask_with_depth(mask[0, 0], depth[0, 0], torch.from_numpy(observed))
    before, after = iou(mask[0, 0].numpy(), visible), iou(refined.numpy(), visible)
    assert after > before + 0.1 and after >= 0.85, (before, after)
    mujoco_renderer.close()


def test_refinement_keeps_pixels_without_evidence() -> None:
    mask = torch.ones(2, 3, dtype=torch.bool)
    robot = torch.full((2, 3), 1.0)
    observed = torch.tensor([[0.5, 0.995, float("nan")], [0.0, float("inf"), 2.0]])
    refined = refine_mask_with_depth(mask, robot, observed, tolerance=0.01)
    assert refined.tolist() == [[False, True, True], [True, True, True]]
    with pytest.raises(ValueError, match="one shape"):
        refine_mask_with_depth(mask, robot, observed[:1])
    with pytest.raises(ValueError, match="tolerance"):
        refine_mask_with_depth(mask, robot, observed, tolerance=-1.0)


def test_bad_inputs_are_rejected() -> None:
    spec = robot_spec("ur5")
    views = cameras(1.0)
    renderer = TorchMaskRenderer(spec, views)
    poses = Kinematics.from_spec(spec).link_poses(torch.zeros(2, 6))
    bad = dict(poses)
    bad["forearm_link"] = poses["forearm_link"].clone()
    bad["forearm_link"][1, 0, 3] = float("nan")
    with pytest.raises(ValueError, match="forearm_link"):
        renderer.render(bad)
    with pytest.raises(ValueError, match=r"shape \[B, 4, 4\]"):
        renderer.render({**poses, "forearm_link": poses["forearm_link"][0]})
    with pytest.raises(ValueError, match="lacks links"):
        renderer.render({k: v for k, v in poses.items() if k != "wrist_2_link"})
    with pytest.raises(ValueError, match="finite"):
        renderer.render_joints(torch.tensor([[0.0, float("inf"), 0, 0, 0, 0]]))
    with pytest.raises(ValueError):
        renderer.render_joints(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="one resolution"):
        TorchMaskRenderer(spec, [views[0], cameras(1.0, 32, 24)[1]])
    with pytest.raises(ValueError, match="unique"):
        TorchMaskRenderer(spec, [views[0], views[0]])
    with pytest.raises(ValueError, match="tolerance_px"):
        TorchMaskRenderer(spec, views, tolerance_px=-1.0)

    scene = robot_scene(spec, views)
    mujoco_renderer = MujocoMaskRenderer(scene.model, scene.ids, views)
    with pytest.raises(ValueError, match="finite"):
        mujoco_renderer.render(np.full((1, 6), np.nan))
    with pytest.raises(ValueError, match=r"\[B, J\]"):
        mujoco_renderer.render(np.zeros(6))
    with pytest.raises(ValueError, match="'top' is not in the model"):
        MujocoMaskRenderer(scene.model, scene.ids, [Camera.look_at("top", (0, 0, 1), (0, 0.1, 0), 50.0, 64, 48)])
    mujoco_renderer.close()


TOY_URDF = """<robot name="toy">
  <link name="base"><collision><geometry><cylinder radius="0.05" length="0.1"/></geometry></collision></link>
  <link name="arm">
    <collision><origin xyz="0 0 0.15"/><geometry><box size="0.04 0.06 0.3"/></geometry></collision>
    <collision><origin xyz="0 0 0.32"/><geometry><sphere radius="0.05"/></geometry></collision>
    <inertial><mass value="0.5"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="10" velocity="1"/></joint>
  <joint name="j2" type="fixed"><parent link="arm"/><child link="tip"/><origin xyz="0 0 0.37"/></joint>
</robot>"""


def test_primitive_shapes_match_mujoco(tmp_path: Path) -> None:
    """Cylinders, boxes and spheres from URDF primitives are rendered like MuJoCo renders them."""
    (tmp_path / "toy.urdf").write_text(TOY_URDF)
    spec = RobotSpec(
        name="toy", urdf=tmp_path / "toy.urdf", ee_link="tip", arm_joints=("j1",), home=(0.0,),
        base_position=(-0.1, 0.0, 0.0), workspace=Workspace(low=(-0.1, -0.1, 0.0), high=(0.1, 0.1, 0.1)),
    )
    views = cameras(0.6)
    scene = robot_scene(spec, views)
    q = torch.linspace(-1.5, 1.5, 12, dtype=torch.float64)[:, None]
    truth = MujocoMaskRenderer(scene.model, scene.ids, views).render(q.numpy())
    masks = TorchMaskRenderer(spec, views).render_joints(q)
    assert iou(masks.numpy(), truth).mean() >= 0.9
