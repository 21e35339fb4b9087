"""Pinhole cameras in the OpenCV convention, their JSON files, and their MuJoCo counterparts.

Conventions
-----------
* Camera frame: x right, y down, z forward (out of the lens). ``world_to_camera`` maps homogeneous world
  points to camera coordinates; ``K`` maps camera coordinates to pixels ``(u, v) = (column, row)``.
* Pixel (0, 0) is the *centre* of the top-left pixel, so a W x H image spans u in [-0.5, W - 0.5] and a
  centred principal point is ``((W - 1) / 2, (H - 1) / 2)``. Resizing an image by ``s`` maps ``u`` to
  ``s (u + 0.5) - 0.5`` (what ``cv2.resize`` does), which is how :meth:`Camera.with_resolution` scales ``K``.
* Depth is camera z in metres (distance along the optical axis, not along the ray).

MuJoCo
------
A MuJoCo camera looks down its -z axis with +y up; flipping y and z turns it into the OpenCV frame
(``_AXIS_FLIP``, the only place where the two conventions meet). Rendering a camera at W x H pixels with
MuJoCo's OpenGL renderer (checked by rendering in ``tests/test_camera.py``) gives

* for a ``fovy`` camera: ``fx = fy = (H / 2) / tan(fovy / 2)`` and a centred principal point;
* for a camera with ``sensorsize = (s_w, s_h)``, ``focal = (f_x, f_y)`` and ``principal = (p_x, p_y)``
  (all lengths, i.e. ``model.cam_sensorsize`` and ``model.cam_intrinsic``): the sensor is stretched over the
  whole rendered image, ``fx = f_x W / s_w``, ``fy = f_y H / s_h``, ``cx = (W - 1) / 2 - p_x W / s_w`` and
  ``cy = (H - 1) / 2 - p_y H / s_h``. The camera's ``resolution`` only converts ``focalpixel`` /
  ``principalpixel`` to lengths; the render size decides the pixel grid.

:meth:`Camera.mujoco_camera_attributes` and :meth:`Camera.add_to_spec` write ``fovy`` when ``K`` is a
square-pixel, centred camera (exact: MuJoCo stores ``fovy`` in double precision) and otherwise
``sensorsize = resolution = (W, H)`` with ``focal`` and ``principal`` in pixels (only ratios matter). MuJoCo
stores those in float32, so such intrinsics come back to within about 1e-7 relative (2e-5 px at f = 300 px);
poses round-trip to double precision.

Depth images from ``mujoco.Renderer`` (``enable_depth_rendering()``) are already camera z in metres: the
renderer inverts its reversed-Z depth buffer ``b`` as ``z = f n / (n + b (f - n))`` with
``n = model.vis.map.znear * model.stat.extent`` and ``f = model.vis.map.zfar * model.stat.extent``, so they
compare directly with the depth returned by :meth:`Camera.project`.

Camera file
-----------
A JSON object with ``name`` (string), ``width`` and ``height`` (positive integers), ``K`` (3x3 nested lists),
``world_to_camera`` (4x4 nested lists, rigid) and an optional ``metadata`` object (e.g. ``rmse_px`` and
``source`` from :func:`rac_core.calibration.run_calibration`)::

    {"name": "front", "width": 640, "height": 480,
     "K": [[615.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]],
     "world_to_camera": [[...], [...], [...], [0.0, 0.0, 0.0, 1.0]],
     "metadata": {"rmse_px": 0.8}}

Why one module: the camera model, its JSON file and its MuJoCo counterpart implement the conventions
above and are tested against each other.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, NamedTuple, TypeVar

import numpy as np
import torch

from rac_core.io import TextFileError, atomic_write_text, read_small_text

if TYPE_CHECKING:  # mujoco is imported lazily: importing it fixes the GL backend (MUJOCO_GL) for the process.
    import mujoco

__all__ = ["Camera", "CameraFileError", "Intrinsics", "read_json", "resized_intrinsics", "JSON_MAX_BYTES"]

JSON_MAX_BYTES = 4 * 1024 * 1024
"""Largest camera, intrinsics or correspondence JSON file read (a camera file is under 2 kB)."""

# Rows: MuJoCo camera axes expressed in OpenCV camera axes (and back: the matrix is its own inverse).
_AXIS_FLIP = np.diag([1.0, -1.0, -1.0])
_ORTHONORMAL_TOL = 1e-6
_FILE_FIELDS = ("name", "width", "height", "K", "world_to_camera", "metadata")

ArrayT = TypeVar("ArrayT", torch.Tensor, np.ndarray)


def resized_intrinsics(K: np.ndarray, size: tuple[int, int], new_size: tuple[int, int]) -> np.ndarray:
    """Pinhole ``K [..., 3, 3]`` of images ``size`` (W, H) resized to ``new_size``; pixel centres
    scale about the image edges (pixel i covers [i, i + 1))."""
    sx, sy = new_size[0] / size[0], new_size[1] / size[1]
    S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return S @ K


class CameraFileError(ValueError):
    """A camera or intrinsics file is missing, unreadable or has an invalid field; the message names both."""


class Intrinsics(NamedTuple):
    """Pinhole intrinsics: ``K`` [3, 3] for images of ``width`` x ``height`` pixels."""

    K: np.ndarray
    width: int
    height: int

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str) -> "Intrinsics":
        """Read ``K``, ``width`` and ``height`` from a parsed JSON object (other fields are ignored).

        Raises:
            CameraFileError: naming ``source`` and the missing or invalid field.
        """
        if not isinstance(data, Mapping):
            raise CameraFileError(f"{source}: expected a JSON object with fields 'K', 'width', 'height'")
        K = _matrix_field(data, "K", (3, 3), source)
        return cls(K, _size_field(data, "width", source), _size_field(data, "height", source))


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated pinhole camera.

    Attributes:
        name: view name, e.g. ``"front"``.
        K: [3, 3] intrinsics with last row (0, 0, 1) and positive focal lengths.
        world_to_camera: [4, 4] rigid transform (OpenCV camera frame).
        width: image width W in pixels.
        height: image height H in pixels.
        metadata: JSON-serialisable facts about where the camera came from (saved with it).
    """

    name: str
    K: np.ndarray
    world_to_camera: np.ndarray
    width: int
    height: int
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        T = np.asarray(self.world_to_camera, dtype=np.float64)
        where = f"camera {self.name!r}"
        if K.shape != (3, 3) or T.shape != (4, 4):
            raise ValueError(f"{where}: K must be 3x3 and world_to_camera 4x4, got {K.shape}, {T.shape}")
        if not (np.isfinite(K).all() and np.isfinite(T).all()):
            raise ValueError(f"{where}: K and world_to_camera must be finite")
        for label, size in (("width", self.width), ("height", self.height)):
            if not isinstance(size, (int, np.integer)) or isinstance(size, bool) or size <= 0:
                raise ValueError(f"{where}: {label} must be a positive integer, got {size!r}")
        if not np.array_equal(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0.0 or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(
                f"{where}: K must look like [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got {K.tolist()}"
            )
        R = T[:3, :3]
        if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError(f"{where}: world_to_camera must have last row [0, 0, 0, 1], got {T[3].tolist()}")
        if np.abs(R @ R.T - np.eye(3)).max() > _ORTHONORMAL_TOL or np.linalg.det(R) <= 0:
            raise ValueError(f"{where}: the rotation in world_to_camera is not a proper rotation (orthonormal, det +1)")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "world_to_camera", T)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "metadata", dict(self.metadata))

    # ------------------------------------------------------------------ construction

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

    @classmethod
    def from_mujoco(
        cls,
        model: "mujoco.MjModel",
        data: "mujoco.MjData",
        camera: str | int,
        width: int,
        height: int,
        name: str | None = None,
    ) -> "Camera":
        """The camera MuJoCo renders for ``camera`` at ``width`` x ``height`` pixels.

        The pose is read from ``data.cam_xpos`` / ``data.cam_xmat``, so run ``mujoco.mj_forward`` (or
        ``mj_kinematics``) first. Intrinsics follow the render size, see the module docstring.

        Args:
            model, data: the compiled model and its state.
            camera: camera name or index in ``model``.
            width, height: size of the images that will be rendered.
            name: name of the returned camera (default: the MuJoCo camera's name, or ``camera<index>``).

        Raises:
            ValueError: unknown camera, orthographic camera, or sensor intrinsics with zero sizes.
        """
        import mujoco

        cam_id = _mujoco_camera_id(model, camera)
        label = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, cam_id) or f"camera{cam_id}"
        if int(model.cam_projection[cam_id]) != int(mujoco.mjtProjection.mjPROJ_PERSPECTIVE):
            raise ValueError(f"MuJoCo camera {label!r} is not a perspective camera")
        sensor = model.cam_sensorsize[cam_id].astype(np.float64)
        if sensor[1] > 0:  # the renderer's own test for "intrinsics are active"
            f_x, f_y, p_x, p_y = model.cam_intrinsic[cam_id].astype(np.float64)
            if sensor[0] <= 0 or f_x <= 0 or f_y <= 0:
                raise ValueError(
                    f"MuJoCo camera {label!r}: sensorsize {sensor.tolist()} and focal {[f_x, f_y]} must be positive"
                )
            sx, sy = width / sensor[0], height / sensor[1]
            cx, cy = (width - 1) / 2.0 - p_x * sx, (height - 1) / 2.0 - p_y * sy
            K = np.array([[f_x * sx, 0.0, cx], [0.0, f_y * sy, cy], [0.0, 0.0, 1.0]])
        else:
            f = (height / 2.0) / math.tan(math.radians(float(model.cam_fovy[cam_id])) / 2.0)
            K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
        R = _AXIS_FLIP @ data.cam_xmat[cam_id].reshape(3, 3).T
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ data.cam_xpos[cam_id]
        return cls(name=name or label, K=K, world_to_camera=T, width=width, height=height)

    # ------------------------------------------------------------------ geometry

    @property
    def center(self) -> np.ndarray:
        """[3] camera centre (optical centre) in world coordinates."""
        R, t = self.world_to_camera[:3, :3], self.world_to_camera[:3, 3]
        return -R.T @ t

    def project(self, points: ArrayT) -> tuple[ArrayT, ArrayT]:
        """Project world points to pixels.

        Args:
            points: [..., 3] world coordinates, a torch tensor (any float dtype/device, differentiable) or a
                numpy array (results are then numpy arrays).

        Returns:
            pixels [..., 2] as (u, v) = (column, row), and depth [...] = camera z in metres. Pixels of points
            with depth <= 0 (behind the camera) are meaningless; mask them with ``depth > 0``.
        """
        pts, as_numpy = _as_tensor(points)
        T = torch.as_tensor(self.world_to_camera, dtype=pts.dtype, device=pts.device)
        K = torch.as_tensor(self.K, dtype=pts.dtype, device=pts.device)
        cam = pts @ T[:3, :3].T + T[:3, 3]
        depth = cam[..., 2]
        uv = cam @ K.T
        pixels = uv[..., :2] / uv[..., 2:3].clamp_min(1e-9)
        return (pixels.numpy(), depth.numpy()) if as_numpy else (pixels, depth)

    def backproject(self, pixels: ArrayT, depth: ArrayT) -> ArrayT:
        """Lift pixels with known depth back to world points (the inverse of :meth:`project`).

        Args:
            pixels: [..., 2] (u, v) pixel coordinates, torch or numpy.
            depth: [...] camera z in metres (e.g. a rendered depth image), broadcastable with ``pixels[..., 0]``.

        Returns:
            [..., 3] world points, numpy if ``pixels`` is numpy, else a tensor on ``pixels``' dtype/device.
        """
        pix, as_numpy = _as_tensor(pixels)
        z = _as_tensor(depth)[0].to(dtype=pix.dtype, device=pix.device)
        T = torch.as_tensor(self.world_to_camera, dtype=pix.dtype, device=pix.device)
        K_inv = torch.as_tensor(np.linalg.inv(self.K), dtype=pix.dtype, device=pix.device)
        rays = torch.cat([pix, torch.ones_like(pix[..., :1])], dim=-1) @ K_inv.T  # z = 1 on every ray
        cam = rays * z[..., None]
        world = (cam - T[:3, 3]) @ T[:3, :3]  # R^T (x - t), written for row vectors
        return world.numpy() if as_numpy else world

    def with_resolution(self, width: int, height: int) -> "Camera":
        """The same camera for images resized to ``width`` x ``height`` (pixel centres scale about the edges)."""
        if (width, height) == (self.width, self.height):
            return self
        if width <= 0 or height <= 0:
            raise ValueError(f"camera {self.name!r}: width and height must be positive, got {width}x{height}")
        K = resized_intrinsics(self.K, (self.width, self.height), (width, height))
        return Camera(self.name, K, self.world_to_camera, width, height, self.metadata)

    # ------------------------------------------------------------------ MuJoCo export

    def mujoco_camera_attributes(self) -> dict[str, str]:
        """Attributes of an MJCF ``<camera>`` in ``<worldbody>`` that renders exactly this camera.

        Returns ``name``, ``pos``, ``xyaxes`` and either ``fovy`` (square pixels, centred principal point) or
        ``sensorsize``, ``resolution``, ``focal`` and ``principal`` in pixels. Set the model's
        ``<visual><global offwidth offheight>`` to at least the image size to render offscreen.

        Raises:
            ValueError: if ``K`` has skew, which MuJoCo cameras cannot represent.
        """
        pos, axes, fovy, focal, principal = self._mujoco_parameters()
        attributes = {"name": self.name, "pos": _numbers(pos), "xyaxes": _numbers(np.concatenate([axes[0], axes[1]]))}
        if fovy is not None:
            attributes["fovy"] = _numbers([fovy])
        else:
            size = f"{self.width} {self.height}"
            attributes.update(sensorsize=size, resolution=size, focal=_numbers(focal), principal=_numbers(principal))
        return attributes

    def add_to_spec(self, body: "mujoco.MjsBody") -> "mujoco.MjsCamera":
        """Add this camera to a MuJoCo spec body (pass ``spec.worldbody`` for a fixed camera).

        The pose is set in ``body``'s frame, so it is the world pose only for the world body (or a body at
        the origin). Intrinsics are written as in :meth:`mujoco_camera_attributes`.
        """
        import mujoco

        pos, axes, fovy, focal, principal = self._mujoco_parameters()
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, axes.T.flatten())  # MuJoCo frame matrices hold the axes as columns
        cam = body.add_camera(name=self.name, pos=pos, quat=quat)
        if fovy is not None:
            cam.fovy = fovy
        else:
            cam.sensor_size = [self.width, self.height]
            cam.resolution = [self.width, self.height]
            cam.focal_length = focal
            cam.principal_length = principal
        return cam

    def _mujoco_parameters(self) -> tuple[np.ndarray, np.ndarray, float | None, list[float], list[float]]:
        """(camera centre, MuJoCo axes as rows [3, 3], fovy or None, focal [px], principal offset [px])."""
        (fx, skew, cx), (_, fy, cy) = self.K[0], self.K[1]
        if skew != 0.0:
            raise ValueError(f"camera {self.name!r}: MuJoCo cameras cannot represent skew (K[0, 1] = {skew})")
        axes = _AXIS_FLIP @ self.world_to_camera[:3, :3]
        offset = [(self.width - 1) / 2.0 - cx, (self.height - 1) / 2.0 - cy]
        fovy = None
        # fovy is stored in double precision, the sensor intrinsics in float32: prefer fovy whenever it is exact.
        if abs(fx - fy) <= 1e-12 * fx and max(abs(offset[0]), abs(offset[1])) <= 1e-9:
            fovy = math.degrees(2.0 * math.atan((self.height / 2.0) / fy))
        return self.center, axes, fovy, [fx, fy], offset

    # ------------------------------------------------------------------ files

    def to_dict(self) -> dict[str, Any]:
        """The camera file's JSON object (see the module docstring)."""
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "world_to_camera": self.world_to_camera.tolist(),
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "camera") -> "Camera":
        """Build a camera from a camera file's JSON object.

        Raises:
            CameraFileError: naming ``source`` and the missing, unknown or invalid field.
        """
        if not isinstance(data, Mapping):
            raise CameraFileError(f"{source}: expected a JSON object with fields {', '.join(_FILE_FIELDS[:5])}")
        unknown = sorted(set(data) - set(_FILE_FIELDS))
        if unknown:
            raise CameraFileError(f"{source}: unknown field(s) {unknown}; expected {list(_FILE_FIELDS)}")
        name = _required(data, "name", source)
        if not isinstance(name, str) or not name:
            raise CameraFileError(f"{source}: field 'name' must be a non-empty string, got {name!r}")
        K, width, height = Intrinsics.from_dict(data, source)
        world_to_camera = _matrix_field(data, "world_to_camera", (4, 4), source)
        metadata = data.get("metadata", {})
        if not isinstance(metadata, Mapping):
            raise CameraFileError(f"{source}: field 'metadata' must be a JSON object, got {type(metadata).__name__}")
        try:
            return cls(name, K, world_to_camera, width, height, metadata)
        except ValueError as exc:
            raise CameraFileError(f"{source}: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write the camera file atomically (readers see the old file or the new one), creating parent folders."""
        try:
            text = json.dumps(self.to_dict(), indent=2, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"camera {self.name!r}: metadata must be JSON-serialisable and finite: {exc}") from None
        atomic_write_text(path, text + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "Camera":
        """Read a camera file written by :meth:`save` (or by hand, see the module docstring).

        Raises:
            CameraFileError: e.g. ``cameras/front.json: field 'K' must be a 3x3 matrix, got 2x3``.
        """
        return cls.from_dict(read_json(path), str(path))


def read_json(path: str | Path) -> Any:
    """Parse a JSON file of at most :data:`JSON_MAX_BYTES`; raise :class:`CameraFileError` naming the
    file when it is missing, not a regular file, too large or malformed."""
    try:
        text = read_small_text(path, JSON_MAX_BYTES)
    except (FileNotFoundError, TextFileError) as exc:
        raise CameraFileError(str(exc)) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CameraFileError(f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None


def _required(data: Mapping[str, Any], key: str, source: str) -> Any:
    if key not in data:
        raise CameraFileError(f"{source}: missing field {key!r}")
    return data[key]


def _size_field(data: Mapping[str, Any], key: str, source: str) -> int:
    value = _required(data, key, source)
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise CameraFileError(f"{source}: field {key!r} must be a positive integer, got {value!r}")
    return value


def _matrix_field(data: Mapping[str, Any], key: str, shape: tuple[int, int], source: str) -> np.ndarray:
    value = _required(data, key, source)
    expected = f"a {shape[0]}x{shape[1]} matrix"
    try:
        matrix = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CameraFileError(f"{source}: field {key!r} must be {expected} of numbers, got {value!r}") from None
    if matrix.shape != shape:
        got = f"{matrix.shape[0]}x{matrix.shape[1]}" if matrix.ndim == 2 else f"shape {matrix.shape}"
        raise CameraFileError(f"{source}: field {key!r} must be {expected}, got {got}")
    if not np.isfinite(matrix).all():
        raise CameraFileError(f"{source}: field {key!r} must contain only finite numbers")
    return matrix


def _mujoco_camera_id(model: "mujoco.MjModel", camera: str | int) -> int:
    import mujoco

    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
    if isinstance(camera, str):
        if camera not in names:
            raise ValueError(f"MuJoCo model has no camera named {camera!r}; it has {names}")
        return names.index(camera)
    if not 0 <= camera < model.ncam:
        raise ValueError(f"MuJoCo camera index {camera} out of range; the model has {model.ncam} camera(s)")
    return int(camera)


def _as_tensor(x: torch.Tensor | np.ndarray) -> tuple[torch.Tensor, bool]:
    """``x`` as a floating tensor, and whether it came in as numpy."""
    if isinstance(x, torch.Tensor):
        return x, False
    array = np.asarray(x)
    if not np.issubdtype(array.dtype, np.floating):
        array = array.astype(np.float64)
    return torch.tensor(array), True


def _numbers(values: Any) -> str:
    # repr gives the shortest decimal that parses back to the same double.
    return " ".join(repr(float(v)) for v in values)
