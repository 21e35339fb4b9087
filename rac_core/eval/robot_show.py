"""Look at a robot before using it: its torch masks over the real MuJoCo tabletop render.

:func:`show_robot` puts the robot at home in the tabletop scene, renders every view with MuJoCo
(:class:`rac_core.sim.env.TabletopEnv`), computes the torch mask (:meth:`ArmRobot.masks`, what the
planner sees) and MuJoCo's segmentation of the robot silhouette
(:class:`rac_core.robot.masks.MujocoMaskRenderer`, the contract's reference), and writes one PNG per
view:

* left: the MuJoCo image as the models see it, upscaled nearest-neighbour by ``scale``;
* right: the same image with the torch mask filled semi-transparent (cyan) and the outline of
  MuJoCo's mask (magenta) drawn on top.

Masks are compared at the scene's own resolution (64 x 48 by default, where planning happens), and
upscaled without interpolation so every working pixel is a visible ``scale x scale`` block: a
disagreement of one pixel shows as a cyan block outside the magenta outline, or a gap inside it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from rac_core.io import atomic_write_bytes, encode_png  # noqa: E402
from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW, SceneConfig  # noqa: E402

__all__ = ["ViewReport", "default_scene", "overlay", "show_robot"]

TORCH_FILL = np.array([0, 220, 255], dtype=np.float64)  # RGB cyan: the torch mask
MUJOCO_EDGE = np.array([255, 0, 200], dtype=np.uint8)  # RGB magenta: MuJoCo's mask outline
FILL_ALPHA = 0.45


@dataclass(frozen=True)
class ViewReport:
    """How well the torch mask matches MuJoCo's in one view.

    Attributes:
        view: camera name.
        path: the PNG written.
        iou: IoU of the torch mask against MuJoCo's segmentation, in [0, 1].
        mujoco_share: fraction of the view's pixels that are robot in MuJoCo's segmentation.
        torch_share: fraction of the view's pixels that are robot in the torch mask.
        size: (width, height) of the working image the masks were compared at.
    """

    view: str
    path: Path
    iou: float
    mujoco_share: float
    torch_share: float
    size: tuple[int, int]

    def describe(self) -> str:
        """One line: ``front: IoU 0.934, robot 21.3% of pixels (torch 22.0%), 64x48 -> out/front.png``."""
        w, h = self.size
        return (
            f"{self.view}: IoU {self.iou:.3f} (torch vs MuJoCo), robot {self.mujoco_share:.1%} of pixels "
            f"(torch {self.torch_share:.1%}), {w}x{h} -> {self.path}"
        )


def default_scene() -> SceneConfig:
    """The tabletop with both standard views (front and side) at their working size."""
    return SceneConfig(cameras=[FRONT_VIEW, SIDE_VIEW])


def show_robot(
    kind: str,
    out_dir: str | Path,
    variant_fields: dict[str, Any] | None = None,
    scene: SceneConfig | None = None,
    scale: int = 6,
) -> list[ViewReport]:
    """Render robot ``kind`` at home in every view of ``scene`` and write ``<out_dir>/<view>.png``.

    Args:
        kind: robot kind (see ``rac plugins``).
        out_dir: folder for the PNGs (created).
        variant_fields: robot variant (see :class:`rac_core.robot.arm.VariantConfig`).
        scene: the scene (default :func:`default_scene`); its cameras are the views.
        scale: nearest-neighbour upscaling of the PNGs, >= 1. Each PNG is
            ``[H * scale, 2 * W * scale]`` (plain image beside the overlay).

    Returns:
        One :class:`ViewReport` per view, in the scene's camera order.

    Raises:
        UnknownKindError: no such robot kind.
        ValueError: a bad variant, scene or scale.
    """
    if scale < 1:
        raise ValueError(f"scale must be >= 1, got {scale}")
    from rac_core.build import registered_spec
    from rac_core.robot.arm import ArmRobot
    from rac_core.sim.env import TabletopEnv

    spec, variant = registered_spec(kind, variant_fields)
    env = TabletopEnv(spec, scene or default_scene(), variant)
    try:
        obs = env.reset(settle_seconds=0.0)  # exactly the spec's home, nothing moved by gravity
        truth = _mujoco_masks(env)
    finally:
        env.close()
    ours = ArmRobot(spec, variant).masks(torch.from_numpy(obs.joints[None].astype(np.float64)), torch.tensor([obs.gripper]), env.cameras)
    ours = ours[0].cpu().numpy()
    out = Path(out_dir)
    reports = []
    for v, camera in enumerate(env.cameras):
        path = out / f"{camera.name}.png"
        atomic_write_bytes(path, encode_png(overlay(obs.images[v], ours[v], truth[v], scale)))
        reports.append(_report(camera.name, path, ours[v], truth[v]))
    return reports


def _mujoco_masks(env: Any) -> np.ndarray:
    """[V, H, W] bool robot silhouettes (segmentation, objects hidden) of the environment's current state."""
    from rac_core.robot.masks import MujocoMaskRenderer

    renderer = MujocoMaskRenderer(env.model, env.scene.robot, env.cameras)
    try:
        return np.stack(renderer.masks(env.data, robot_only=True))
    finally:
        renderer.close()


def _report(view: str, path: Path, ours: np.ndarray, truth: np.ndarray) -> ViewReport:
    """Scores of one view's torch mask ``ours [H, W]`` against MuJoCo's ``truth [H, W]``."""
    union = int((ours | truth).sum())
    iou = float((ours & truth).sum() / union) if union else 1.0  # both empty: they agree
    height, width = truth.shape
    return ViewReport(view, path, iou, float(truth.mean()), float(ours.mean()), (width, height))


def overlay(image: np.ndarray, ours: np.ndarray, truth: np.ndarray, scale: int) -> np.ndarray:
    """The PNG's pixels: ``image [H, W, 3]`` uint8 beside itself with ``ours`` [H, W] bool filled and
    ``truth`` [H, W] bool outlined, all upscaled by ``scale``. Returns [H * scale, 2 * W * scale, 3] uint8 RGB."""
    big = _upscale(image, scale)
    fill = _upscale(ours, scale)
    marked = big.astype(np.float64)
    marked[fill] = (1 - FILL_ALPHA) * marked[fill] + FILL_ALPHA * TORCH_FILL
    marked = marked.round().astype(np.uint8)
    marked[_outline(_upscale(truth, scale), max(1, scale // 3))] = MUJOCO_EDGE
    return np.concatenate([big, marked], axis=1)


def _upscale(array: np.ndarray, scale: int) -> np.ndarray:
    """Nearest-neighbour upscaling of ``[H, W, ...]`` to ``[H * scale, W * scale, ...]``."""
    return np.repeat(np.repeat(array, scale, axis=0), scale, axis=1)


def _outline(mask: np.ndarray, width: int) -> np.ndarray:
    """[H, W] bool: the pixels of ``mask`` within ``width`` pixels of its boundary (drawn inside, so
    the outline never covers what lies outside the mask)."""
    kernel = np.ones((2 * width + 1, 2 * width + 1), np.uint8)
    inner = cv2.erode(mask.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    return mask & ~inner



