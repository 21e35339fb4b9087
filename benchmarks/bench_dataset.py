"""Shard compression and read speed on rendered tabletop frames.

    MUJOCO_GL=egl python benchmarks/bench_dataset.py [--episodes 40] [--size 64x48] [--views 1]

Renders random-action episodes of a small MuJoCo scene (textured table, coloured blocks, a capsule arm;
robot masks from the segmentation buffer), writes them with each compression setting and reports bytes
per frame (all views), write time and how fast ``SequenceDataset`` serves random windows of 6 frames.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from rac_core.camera import Camera
from rac_core.data import Episode, SequenceDataset, ShardWriter

SCENE = """
<mujoco>
  <asset>
    <texture name="wood" type="2d" builtin="checker" rgb1=".62 .5 .38" rgb2=".55 .44 .33" width="64" height="64" mark="random" random="0.05"/>
    <material name="table" texture="wood" texrepeat="6 6"/>
  </asset>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0.3 -0.3 1.5" dir="-0.2 0.2 -1" diffuse=".8 .8 .8"/>
    <geom name="floor" type="plane" size="2 2 .1" pos="0 0 -.6" rgba=".3 .3 .32 1"/>
    <geom name="table" type="box" size=".4 .4 .02" pos="0 0 -.02" material="table"/>
    <body name="block0" pos=".1 .05 .025"><freejoint/><geom type="box" size=".025 .025 .025" rgba=".8 .2 .2 1"/></body>
    <body name="block1" pos="-.1 .1 .02"><freejoint/><geom type="box" size=".03 .02 .02" rgba=".2 .6 .25 1"/></body>
    <body name="block2" pos="0 -.12 .02"><freejoint/><geom type="cylinder" size=".02 .02" rgba=".2 .3 .8 1"/></body>
    <body name="base" pos="0 .35 0">
      <geom name="robot_base" type="cylinder" size=".05 .03" pos="0 0 .03" rgba=".15 .15 .17 1"/>
      <body name="link1" pos="0 0 .06">
        <joint name="yaw" type="hinge" axis="0 0 1" range="-1.5 1.5"/>
        <joint name="shoulder" type="hinge" axis="1 0 0" range="-1.2 0.2"/>
        <geom name="robot_upper" type="capsule" fromto="0 0 0 0 -.2 .12" size=".02" rgba=".15 .15 .17 1"/>
        <body name="link2" pos="0 -.2 .12">
          <joint name="elbow" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
          <geom name="robot_fore" type="capsule" fromto="0 0 0 0 -.15 -.1" size=".017" rgba=".5 .5 .55 1"/>
          <geom name="robot_hand" type="box" size=".03 .015 .02" pos="0 -.15 -.12" rgba=".12 .12 .12 1"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def render_episodes(count: int, length: int, size: tuple[int, int], views: int) -> list[Episode]:
    import mujoco

    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    W, H = size
    renderer = mujoco.Renderer(model, H, W)
    cameras = [
        Camera.look_at(f"cam{v}", eye=(0.05 + 0.5 * v, -0.75, 0.55), target=(0.0, 0.0, 0.05), fovy_deg=45.0, width=W, height=H)
        for v in range(views)
    ]
    robot_geoms = {model.geom(n).id for n in ("robot_base", "robot_upper", "robot_fore", "robot_hand")}
    episodes = []
    for seed in range(count):
        rng = np.random.default_rng(seed)
        mujoco.mj_resetData(model, data)
        images = np.empty((length, views, H, W, 3), np.uint8)
        masks = np.empty((length, views, H, W), bool)
        depth = np.empty((length, views, H, W), np.float32)
        qpos = np.zeros((length, 3), np.float32)
        for t in range(length):
            data.qpos[-3:] = np.clip(data.qpos[-3:] + rng.normal(0, 0.08, 3), [-1.5, -1.2, -1.5], [1.5, 0.2, 1.5])
            mujoco.mj_forward(model, data)
            qpos[t] = data.qpos[-3:]
            for v, cam in enumerate(cameras):
                mj_cam = mujoco.MjvCamera()
                mj_cam.type = mujoco.mjtCamera.mjCAMERA_FREE
                center = cam.center
                forward = cam.world_to_camera[2, :3]
                mj_cam.lookat[:] = center + forward * 0.5
                mj_cam.distance = 0.5
                mj_cam.azimuth = np.degrees(np.arctan2(forward[1], forward[0]))
                mj_cam.elevation = np.degrees(np.arcsin(forward[2]))
                renderer.update_scene(data, camera=mj_cam)
                images[t, v] = renderer.render()
                renderer.enable_segmentation_rendering()
                seg = renderer.render()[..., 0]
                renderer.disable_segmentation_rendering()
                masks[t, v] = np.isin(seg, list(robot_geoms))
                renderer.enable_depth_rendering()
                depth[t, v] = renderer.render()
                renderer.disable_depth_rendering()
        ee = rng.uniform(0, 1, (length, 5)).astype(np.float32)
        episodes.append(
            Episode(
                images=images, masks=masks, depth=depth, ee_pose=ee[:, :4], ee_state=ee, joints=qpos, gripper=ee[:, 4].copy(),
                actions=np.diff(ee, axis=0).astype(np.float32), object_poses=np.zeros((length, 3, 7), np.float32),
                robot="capsule-arm", variant="default", seed=seed, camera_names=tuple(c.name for c in cameras),
                intrinsics=np.stack([c.K for c in cameras]), extrinsics=np.stack([c.world_to_camera for c in cameras]), task="random",
            )
        )
    return episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--length", type=int, default=31)
    parser.add_argument("--size", default="64x48", help="W x H")
    parser.add_argument("--views", type=int, default=1)
    parser.add_argument("--reads", type=int, default=2000, help="random windows to read per setting")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    t0 = time.perf_counter()
    episodes = render_episodes(args.episodes, args.length, size, args.views)
    frames = args.episodes * args.length
    pixels = size[0] * size[1] * args.views
    print(f"rendered {frames} frames ({args.size}, {args.views} view(s)) in {time.perf_counter() - t0:.1f} s")
    print("raw B/frame: RGB + mask (+ float32 depth); windows/s: best of 3 passes of random 6-frame windows, one process")
    print(f"{'setting':<8} {'depth':<6} {'B/frame':>8} {'raw':>7} {'ratio':>6} {'write ms/ep':>12} {'windows/s':>10}")
    rng = np.random.default_rng(0)
    for compression, level in (("gzip", 1), ("gzip", 4), ("gzip", 9), ("lzf", 0), (None, 0)):
        for with_depth in (False, True):
            with tempfile.TemporaryDirectory() as folder:
                path = Path(folder) / "s.h5"
                t0 = time.perf_counter()
                with ShardWriter(path, compression=compression, compression_level=max(level, 1)) as writer:
                    for ep in episodes:
                        writer.add(ep if with_depth else _without_depth(ep))
                write_ms = (time.perf_counter() - t0) / len(episodes) * 1e3
                per_frame = path.stat().st_size / frames
                raw = pixels * (4 + 4 * with_depth)
                ds = SequenceDataset(path, split="all")
                rates = []
                for _ in range(3):  # best of three: the machine may be shared
                    picks = rng.integers(0, len(ds), args.reads)
                    t0 = time.perf_counter()
                    for i in picks:
                        ds[int(i)]
                    rates.append(args.reads / (time.perf_counter() - t0))
                name = f"{compression}{level if compression == 'gzip' else ''}" if compression else "none"
                print(f"{name:<8} {with_depth!s:<6} {per_frame:>8.0f} {raw:>7} {per_frame / raw:>6.2f} {write_ms:>12.1f} {max(rates):>10.0f}")


def _without_depth(ep: Episode) -> Episode:
    return dataclasses.replace(ep, depth=None)


if __name__ == "__main__":
    main()
