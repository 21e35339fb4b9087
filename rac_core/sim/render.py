"""Offscreen rendering of the tabletop: RGB, visible-robot masks, depth and robot-free images.

One camera costs one full render (RGB and depth read back together) plus, for masks, one render
with the robot's geom group hidden, which is cheap because the robot holds nearly all of the
scene's triangles. A pixel shows the robot exactly where the robot-free depth differs: the two
renders rasterise every other geom identically, so their depth buffers agree bit for bit except
where a robot surface is nearest. This equals MuJoCo's segmentation rendering (tested) at a fraction
of its cost, since segmentation redraws the robot.

Goal images may also show things that are not in the model at all (:meth:`SceneRenderer.render_world_with`):
:class:`Capsule` primitives are appended to the render's scene after MuJoCo has filled it from the
model, so they have no body, no joint and no collision, and the physics never sees them; their
pixels come from MuJoCo's segmentation rendering of that same scene.

Antialiasing is supersampling: each view is drawn at ``k`` times its resolution without MSAA and
box-filtered down (RGB and depth averaged, a mask pixel set where the robot covers at least half of
its samples). With Mesa's software rasteriser MSAA costs 2.5-3x a plain render at 64 x 48; 2x2
supersampling costs about 1.2-1.5x and gives the same 4 samples per pixel.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from rac_core.sim.scene import ROBOT_GROUP, Scene  # noqa: E402

__all__ = ["Capsule", "Frames", "SceneRenderer"]


@dataclass(frozen=True)
class Frames:
    """What one render of every view returns (V views, H x W pixels).

    Attributes:
        images: [V, H, W, 3] uint8 RGB.
        masks: [V, H, W] bool visible robot pixels, or None when not requested.
        depth: [V, H, W] float32 camera z in metres, or None when not requested.
    """

    images: np.ndarray
    masks: np.ndarray | None
    depth: np.ndarray | None


@dataclass(frozen=True)
class Capsule:
    """A capsule drawn into one render only (:meth:`SceneRenderer.render_world_with`): not part of the
    MuJoCo model, so nothing collides with it and no state holds it.

    Attributes:
        start: (x, y, z) centre of one cap, world frame, metres.
        end: (x, y, z) centre of the other cap.
        radius: metres, positive.
        rgba: colour, each channel in [0, 1].
    """

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    radius: float
    rgba: tuple[float, float, float, float]


class SceneRenderer:
    """Renders a compiled :class:`Scene`'s cameras from an ``MjData`` whose kinematics are current.

    Args:
        scene: the scene (its cameras share one resolution).
        supersample: samples per pixel along each axis (1: no antialiasing).

    Raises:
        ValueError: the cameras have different resolutions, or ``supersample`` < 1.
    """

    def __init__(self, scene: Scene, supersample: int = 2) -> None:
        sizes = {(c.height, c.width) for c in scene.cameras}
        if len(sizes) != 1:
            raise ValueError(f"all scene cameras must share one resolution, got (H, W) = {sorted(sizes)}")
        if supersample < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        ((self.height, self.width),) = sizes
        self.supersample = supersample
        self.model = scene.model
        self._camera_ids = [self.model.camera(c.name).id for c in scene.cameras]
        s = supersample
        self._rect = mujoco.MjrRect(0, 0, self.width * s, self.height * s)
        self._gl = mujoco.GLContext(self.width * s, self.height * s)
        self._gl.make_current()
        self._context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(self.model, maxgeom=max(100, 2 * self.model.ngeom))
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._everything = mujoco.MjvOption()
        self._no_robot = mujoco.MjvOption()
        self._no_robot.geomgroup[ROBOT_GROUP] = 0
        hi = (self.height * s, self.width * s)
        self._rgb = np.empty((*hi, 3), dtype=np.uint8)
        self._depth = np.empty(hi, dtype=np.float32)
        self._depth_world = np.empty(hi, dtype=np.float32)
        extent = self.model.stat.extent
        near, far = np.float32(self.model.vis.map.znear * extent), np.float32(self.model.vis.map.zfar * extent)
        # Reversed-Z perspective buffer b -> camera z = d / (b + c), as mujoco.Renderer inverts it.
        self._depth_c = float(np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5))
        self._depth_d = float(np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near)))

    def close(self) -> None:
        """Free the GL resources (the renderer is unusable afterwards)."""
        if self._gl is not None:
            self._gl.make_current()
            self._context.free()
            self._gl.free()
            self._gl = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown may have torn the GL library down first
            pass

    def render(self, data: mujoco.MjData, masks: bool = True, depth: bool = False) -> Frames:
        """All views of ``data``: images, and masks / depth where asked for."""
        V = len(self._camera_ids)
        images = np.empty((V, self.height, self.width, 3), dtype=np.uint8)
        mask_out = np.empty((V, self.height, self.width), dtype=bool) if masks else None
        depth_out = np.empty((V, self.height, self.width), dtype=np.float32) if depth else None
        self._gl.make_current()
        for v, camera_id in enumerate(self._camera_ids):
            need_depth = masks or depth
            self._draw(data, camera_id, self._everything)
            mujoco.mjr_readPixels(self._rgb, self._depth if need_depth else None, self._rect, self._context)
            images[v] = self._downsample_rgb()
            if depth:
                depth_out[v] = self._downsample_depth()  # type: ignore[index]
            if masks:
                self._draw(data, camera_id, self._no_robot)
                mujoco.mjr_readPixels(None, self._depth_world, self._rect, self._context)
                mask_out[v] = self._downsample_mask(self._depth != self._depth_world)  # type: ignore[index]
        return Frames(images, mask_out, depth_out)

    def render_world(self, data: mujoco.MjData) -> np.ndarray:
        """Images ``[V, H, W, 3]`` of ``data`` with the robot hidden."""
        images = np.empty((len(self._camera_ids), self.height, self.width, 3), dtype=np.uint8)
        self._gl.make_current()
        for v, camera_id in enumerate(self._camera_ids):
            self._draw(data, camera_id, self._no_robot)
            mujoco.mjr_readPixels(self._rgb, None, self._rect, self._context)
            images[v] = self._downsample_rgb()
        return images

    def render_world_with(self, data: mujoco.MjData, capsules: Sequence[Capsule]) -> tuple[np.ndarray, np.ndarray]:
        """Images ``[V, H, W, 3]`` of ``data`` with the robot hidden and ``capsules`` drawn in, and the
        capsules' pixels ``[V, H, W]`` bool.

        Outside the capsules' pixels the images equal :meth:`render_world`'s exactly: the capsules are
        appended to the same scene, and without shadows they change no other sample. The pixels are
        MuJoCo's segmentation rendering of that scene at the supersampled resolution; a pixel is the
        capsules' when any of its samples shows one, since the box filter blends a capsule into every
        pixel it touches (a pixel only partly covered is not the world's colour either).

        Raises:
            ValueError: a capsule with a non-positive or non-finite radius or end point, or more
                capsules than the scene has room for.
        """
        for capsule in capsules:
            ends = np.array([capsule.start, capsule.end], dtype=np.float64)
            if ends.shape != (2, 3) or not np.isfinite(ends).all() or not (np.isfinite(capsule.radius) and capsule.radius > 0):
                raise ValueError(f"a capsule needs finite (x, y, z) ends and a positive radius, got {capsule}")
        V = len(self._camera_ids)
        images = np.empty((V, self.height, self.width, 3), dtype=np.uint8)
        masks = np.empty((V, self.height, self.width), dtype=bool)
        scene = self._scene
        self._gl.make_current()
        for v, camera_id in enumerate(self._camera_ids):
            self._camera.fixedcamid = camera_id
            mujoco.mjv_updateScene(self.model, data, self._no_robot, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value, scene)
            first = self._add_capsules(capsules)
            mujoco.mjr_render(self._rect, scene, self._context)
            mujoco.mjr_readPixels(self._rgb, None, self._rect, self._context)
            images[v] = self._downsample_rgb()
            segment, idcolor = mujoco.mjtRndFlag.mjRND_SEGMENT, mujoco.mjtRndFlag.mjRND_IDCOLOR
            scene.flags[segment], scene.flags[idcolor] = 1, 1
            try:
                mujoco.mjr_render(self._rect, scene, self._context)
            finally:
                scene.flags[segment], scene.flags[idcolor] = 0, 0
            mujoco.mjr_readPixels(self._rgb, None, self._rect, self._context)
            masks[v] = self._downsample_any(self._segment_ids() >= first)
        return images, masks

    def _add_capsules(self, capsules: Sequence[Capsule]) -> int:
        """Append ``capsules`` to the filled scene; returns the segmentation id of the first."""
        scene = self._scene
        first = scene.ngeom
        if first + len(capsules) > scene.maxgeom:
            raise ValueError(f"the render scene holds {scene.maxgeom} geoms; {first} are in use, {len(capsules)} capsules do not fit")
        for capsule in capsules:
            geom = scene.geoms[scene.ngeom]
            capsule_type = mujoco.mjtGeom.mjGEOM_CAPSULE
            mujoco.mjv_initGeom(geom, capsule_type, np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(capsule.rgba, dtype=np.float32))
            mujoco.mjv_connector(geom, capsule_type, float(capsule.radius), np.asarray(capsule.start, dtype=np.float64),
                                 np.asarray(capsule.end, dtype=np.float64))
            geom.category = mujoco.mjtCatBit.mjCAT_DECOR.value
            geom.segid = scene.ngeom  # MuJoCo numbers the model's geoms 0 .. ngeom - 1 the same way
            scene.ngeom += 1
        return first

    def _segment_ids(self) -> np.ndarray:
        """Segmentation ids ``[H*s, W*s]`` (image rows) of the last segmentation render; -1 where nothing was drawn.

        With ``mjRND_IDCOLOR`` MuJoCo writes ``segid + 1`` as little-endian RGB (0: background).
        """
        rgb = self._rgb[::-1].astype(np.int32)
        return rgb[..., 0] + (rgb[..., 1] << 8) + (rgb[..., 2] << 16) - 1

    def _draw(self, data: mujoco.MjData, camera_id: int, option: mujoco.MjvOption) -> None:
        self._camera.fixedcamid = camera_id
        mujoco.mjv_updateScene(self.model, data, option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._context)

    # OpenGL rows run bottom to top: every downsample also flips to image rows.
    def _downsample_rgb(self) -> np.ndarray:
        rgb = self._rgb[::-1]
        if self.supersample == 1:
            return rgb
        return cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA)

    def _downsample_depth(self) -> np.ndarray:
        z = self._depth_d / (self._depth[::-1].astype(np.float64) + self._depth_c)
        if self.supersample > 1:
            s = self.supersample
            z = z.reshape(self.height, s, self.width, s).mean(axis=(1, 3))
        return z.astype(np.float32)

    def _downsample_mask(self, robot: np.ndarray) -> np.ndarray:
        robot = robot[::-1]
        if self.supersample == 1:
            return robot
        s = self.supersample
        samples = robot.view(np.uint8)
        count = np.zeros((self.height, self.width), dtype=np.uint8)
        for i in range(s):
            for j in range(s):
                count += samples[i::s, j::s]
        return count * 2 >= s * s

    def _downsample_any(self, hit: np.ndarray) -> np.ndarray:
        """``[H*s, W*s]`` bool samples (image rows) -> ``[H, W]``: True where any sample of a pixel is."""
        s = self.supersample
        return hit.reshape(self.height, s, self.width, s).any(axis=(1, 3))
