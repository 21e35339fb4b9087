"""Pinhole cameras in the OpenCV convention.

Camera frame: x right, y down, z forward (out of the lens). ``world_to_camera`` maps homogeneous
world points to camera coordinates; ``K`` maps camera coordinates to pixels, pixel (0, 0) being the
centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["Camera"]


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated pinhole camera.

    Attributes:
        name: view name, e.g. ``"front"``.
        K: [3, 3] intrinsics.
        world_to_camera: [4, 4] rigid transform (OpenCV camera frame).
        width: image width W in pixels.
        height: image height H in pixels.
    """

    name: str
    K: np.ndarray
    world_to_camera: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        T = np.asarray(self.world_to_camera, dtype=np.float64)
        if K.shape != (3, 3) or T.shape != (4, 4):
            raise ValueError(f"camera {self.name!r}: K must be 3x3 and world_to_camera 4x4, got {K.shape}, {T.shape}")
        if not (np.isfinite(K).all() and np.isfinite(T).all()):
            raise ValueError(f"camera {self.name!r}: K and world_to_camera must be finite")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera {self.name!r}: width and height must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "world_to_camera", T)

    @classmethod
    def look_at(
        cls,
        name: str,
        eye: tuple[float, float, float],
        target: tuple[float, float, float],
        fovy_deg: float,
        width: int,
        height: int,
        up: tuple[float, float, float] = (0.0, 0.0, 1.0),
    ) -> "Camera":
        """Camera at ``eye`` looking at ``target`` with vertical field of view ``fovy_deg`` and square pixels."""
        eye_v, target_v, up_v = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
        forward = target_v - eye_v
        if np.linalg.norm(forward) < 1e-9:
            raise ValueError(f"camera {name!r}: eye and target coincide")
        z = forward / np.linalg.norm(forward)
        x = np.cross(z, up_v)
        if np.linalg.norm(x) < 1e-9:
            raise ValueError(f"camera {name!r}: viewing direction is parallel to up={up}")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])  # rows: camera axes in world coordinates
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ eye_v
        f = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
        K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        return cls(name=name, K=K, world_to_camera=T, width=width, height=height)

    def project(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Project world points to pixels.

        Args:
            points: [..., 3] world coordinates (any float dtype/device).

        Returns:
            pixels [..., 2] as (u, v) = (column, row), and depth [..., 1-less] = camera z in metres.
        """
        T = torch.as_tensor(self.world_to_camera, dtype=points.dtype, device=points.device)
        K = torch.as_tensor(self.K, dtype=points.dtype, device=points.device)
        cam = points @ T[:3, :3].T + T[:3, 3]
        depth = cam[..., 2]
        uv = cam @ K.T
        pixels = uv[..., :2] / uv[..., 2:3].clamp_min(1e-9)
        return pixels, depth
