"""Ground-truth robot masks from MuJoCo segmentation, and depth-based occlusion refinement.

:class:`MujocoMaskRenderer` renders, per camera, which pixels show robot geoms:

* ``robot_only=True``: the full silhouette, as if nothing else were in the scene (the paper's
  "empty MuJoCo scene with only the robot geometries"); other geoms are hidden while rendering.
* ``robot_only=False``: only the robot pixels that are visible in the full scene; pixels where an
  object occludes the robot are not robot.

:func:`refine_mask_with_depth` is the paper's "Using depth" step: a robot mask computed from the robot
state alone is refined with an observed depth image by dropping pixels where something is closer to the
camera than the robot.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import overload

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from rac_core.camera import Camera  # noqa: E402
from rac_core.robot.mujoco_model import RobotIds  # noqa: E402

__all__ = ["MujocoMaskRenderer", "refine_mask_with_depth"]

MaskArray = torch.Tensor | np.ndarray  # masks and depth images are accepted as either


class MujocoMaskRenderer:
    """Robot masks and depth images rendered by MuJoCo for a set of cameras of a compiled model.

    One ``mujoco.Renderer`` is kept per image resolution and reused across calls.

    Args:
        model: compiled scene containing the robot and MuJoCo cameras named like ``cameras``.
        robot: the robot's ids in ``model`` (:meth:`RobotHandles.bind`).
        cameras: the V views to render, in output order; each one's width/height sets its resolution.

    Raises:
        ValueError: a camera is not in the model, or no camera is given.
    """

    def __init__(self, model: mujoco.MjModel, robot: RobotIds, cameras: Sequence[Camera]) -> None:
        if not cameras:
            raise ValueError("at least one camera is needed")
        model_cameras = [model.camera(i).name for i in range(model.ncam)]
        for camera in cameras:
            if camera.name not in model_cameras:
                raise ValueError(f"camera {camera.name!r} is not in the model; it has {model_cameras}")
        self.model = model
        self.robot = robot
        self.cameras = tuple(cameras)
        self._data = mujoco.MjData(model)
        self._robot_geom = np.zeros(model.ngeom, dtype=bool)
        self._robot_geom[robot.geoms] = True
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    def close(self) -> None:
        """Release the OpenGL contexts."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    def masks(self, data: mujoco.MjData, robot_only: bool = True) -> list[np.ndarray]:
        """Robot masks of the state in ``data``: one bool [H, W] array per camera.

        ``data`` must have current body and camera poses (``mj_forward``, or ``mj_kinematics``
        followed by ``mj_camlight``).
        """
        with self._only_robot(robot_only):
            return self._segment(data)

    def depths(self, data: mujoco.MjData, robot_only: bool = False) -> list[np.ndarray]:
        """Depth images of the state in ``data`` (see :meth:`masks`): camera z in metres, one float32
        [H, W] per camera, of the full scene or (``robot_only``) of the robot alone, ``inf`` where empty."""
        out = []
        with self._only_robot(robot_only):
            for camera in self.cameras:
                depth = self._render(camera, data, segmentation=False).astype(np.float32)
                if robot_only:  # MuJoCo reports the far plane where nothing is drawn
                    depth[self._render(camera, data, segmentation=True)[..., 0] < 0] = np.inf
                out.append(depth)
        return out

    def render(
        self, q_arm: np.ndarray, q_gripper: np.ndarray | None = None, robot_only: bool = True
    ) -> np.ndarray:
        """Masks of B joint configurations, all else as in the model's reference pose.

        Args:
            q_arm: [B, J] arm joint positions.
            q_gripper: [B, G] gripper joint positions, or None to keep them at their reference.
            robot_only: full silhouette (True) or only the visible robot pixels (False).

        Returns:
            [B, V, H, W] bool; all cameras must then share one resolution.

        Raises:
            ValueError: wrong shapes, non-finite positions, or cameras of different resolutions.
        """
        sizes = {(c.height, c.width) for c in self.cameras}
        if len(sizes) != 1:
            raise ValueError(f"batched masks need one resolution for all cameras, got {sorted(sizes)}")
        q_arm = np.asarray(q_arm, dtype=np.float64)
        if q_arm.ndim != 2:
            raise ValueError(f"q_arm must have shape [B, J], got {q_arm.shape}")
        if q_gripper is not None:
            q_gripper = np.asarray(q_gripper, dtype=np.float64)
            if q_gripper.ndim != 2 or len(q_gripper) != len(q_arm):
                raise ValueError(f"q_gripper must have shape [{len(q_arm)}, G], got {q_gripper.shape}")
        (height, width), = sizes
        out = np.zeros((len(q_arm), len(self.cameras), height, width), dtype=bool)
        data = self._data
        with self._only_robot(robot_only):
            for b in range(len(q_arm)):
                self.robot.set_positions(data, q_arm[b], None if q_gripper is None else q_gripper[b])
                mujoco.mj_kinematics(self.model, data)
                mujoco.mj_camlight(self.model, data)  # camera poses; mj_kinematics leaves them stale
                out[b] = np.stack(self._segment(data))
        return out

    def _segment(self, data: mujoco.MjData) -> list[np.ndarray]:
        """Robot pixels per camera with the current geom visibility."""
        out = []
        for camera in self.cameras:
            seg = self._render(camera, data, segmentation=True)
            out.append((seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & self._robot_geom[seg[..., 0]])
        return out

    def _render(self, camera: Camera, data: mujoco.MjData, segmentation: bool) -> np.ndarray:
        """Segmentation [H, W, 2] (object id, type) or depth [H, W] of one camera."""
        key = (camera.height, camera.width)
        renderer = self._renderers.get(key)
        if renderer is None:
            renderer = mujoco.Renderer(self.model, camera.height, camera.width)
            self._renderers[key] = renderer
        if segmentation:
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
        else:
            renderer.disable_segmentation_rendering()
            renderer.enable_depth_rendering()
        renderer.update_scene(data, camera.name)
        return renderer.render()

    @contextmanager
    def _only_robot(self, active: bool) -> Iterator[None]:
        """While active, non-robot geoms are fully transparent, which MuJoCo's scene update skips."""
        hidden = ~self._robot_geom if active else np.zeros_like(self._robot_geom)
        alpha = self.model.geom_rgba[hidden, 3].copy()
        self.model.geom_rgba[hidden, 3] = 0.0
        try:
            yield
        finally:
            self.model.geom_rgba[hidden, 3] = alpha


@overload
def refine_mask_with_depth(
    robot_mask: np.ndarray, robot_depth: MaskArray, observed_depth: MaskArray, tolerance: float = 0.01
) -> np.ndarray: ...
@overload
def refine_mask_with_depth(
    robot_mask: torch.Tensor, robot_depth: MaskArray, observed_depth: MaskArray, tolerance: float = 0.01
) -> torch.Tensor: ...
def refine_mask_with_depth(
    robot_mask: MaskArray, robot_depth: MaskArray, observed_depth: MaskArray, tolerance: float = 0.01
) -> MaskArray:
    """Drop robot pixels that something in the scene occludes.

    A robot pixel is kept unless the observed depth there is closer than the robot's own depth by more
    than ``tolerance`` metres. Pixels without a valid observation (non-finite or <= 0, as depth sensors
    report holes) or without a finite robot depth are kept.

    Args:
        robot_mask: [..., H, W] bool, robot pixels from the robot state alone.
        robot_depth: [..., H, W] depth of the robot surface along the optical axis, metres (any value
            where the mask is False).
        observed_depth: [..., H, W] measured depth, metres, same convention.
        tolerance: depth margin in metres for sensor noise and model error.

    Returns:
        [..., H, W] bool refined mask, a torch tensor or numpy array like ``robot_mask``.

    Raises:
        ValueError: shapes differ or ``tolerance`` is negative or not finite.
    """
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be finite and >= 0, got {tolerance}")
    as_numpy = isinstance(robot_mask, np.ndarray)
    mask, robot, observed = (torch.as_tensor(x) for x in (robot_mask, robot_depth, observed_depth))
    if not (mask.shape == robot.shape == observed.shape):
        raise ValueError(
            f"robot_mask, robot_depth and observed_depth must have one shape, got "
            f"{tuple(mask.shape)}, {tuple(robot.shape)}, {tuple(observed.shape)}"
        )
    dtype = torch.promote_types(torch.promote_types(robot.dtype, observed.dtype), torch.float32)
    robot, observed = robot.to(dtype), observed.to(device=robot.device, dtype=dtype)
    occluded = torch.isfinite(observed) & (observed > 0) & torch.isfinite(robot) & (observed + tolerance < robot)
    refined = mask.to(device=robot.device, dtype=torch.bool) & ~occluded
    return refined.cpu().numpy() if as_numpy else refined
