"""A cheap, deterministic stand-in for the simulator: episodes of moving shapes, for tests and benchmarks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rac_core.data.schema import ACTION_DIM, Episode

__all__ = ["SyntheticEpisodes"]


@dataclass(frozen=True)
class SyntheticEpisodes:
    """``make_episode(seed) -> Episode``: a disc "robot" on a link and coloured blocks over a shaded table.

    The same seed always gives the same arrays. Picklable, so it can be handed to
    :func:`rac_core.data.collect`.

    Attributes:
        length: L frames.
        image_size: (W, H).
        views: view names (V); each view sees the scene shifted by a few pixels.
        joints: J.
        objects: N blocks.
        depth: whether to record depth.
        robot, variant, task: copied into every episode.
    """

    length: int = 31
    image_size: tuple[int, int] = (64, 48)
    views: tuple[str, ...] = ("front",)
    joints: int = 5
    objects: int = 2
    depth: bool = False
    robot: str = "synthetic"
    variant: str = "default"
    task: str = "random"

    def __call__(self, seed: int) -> Episode:
        rng = np.random.default_rng(seed)
        L, V, N = self.length, len(self.views), self.objects
        W, H = self.image_size
        actions = np.zeros((L - 1, ACTION_DIM), np.float32)
        actions[:, :4] = rng.normal(0.0, 0.03, (L - 1, 4))
        actions[:, 4] = rng.integers(0, 2, L - 1)
        start = rng.uniform(0.3, 0.7, 4).astype(np.float32)
        ee_state = np.zeros((L, 5), np.float32)
        ee_state[:, :4] = np.clip(start + np.concatenate([np.zeros((1, 4)), np.cumsum(actions[:, :4], 0)]), 0.0, 1.0)
        ee_state[1:, 4] = actions[:, 4]
        ee_pose = ee_state[:, :4] * np.float32(0.4) - np.float32(0.2)
        blocks = rng.uniform(0.15, 0.85, (N, 2)) + np.cumsum(rng.normal(0.0, 0.005, (L, N, 2)), 0)
        colours = rng.integers(60, 256, (N, 3))

        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        table = np.stack([150 + 40 * yy / H, 120 + 30 * xx / W, 90 + 0 * xx], -1)
        images = np.empty((L, V, H, W, 3), np.uint8)
        masks = np.empty((L, V, H, W), bool)
        for v in range(V):
            shift = 3.0 * v
            for t in range(L):
                frame = table.copy()
                for n in range(N):
                    bx, by = blocks[t, n, 0] * W + shift, blocks[t, n, 1] * H
                    frame[(abs(xx - bx) < W / 16) & (abs(yy - by) < H / 16)] = colours[n]
                ex, ey = ee_state[t, 0] * W + shift, ee_state[t, 1] * H
                disc = (xx - ex) ** 2 + (yy - ey) ** 2 < (W / 12) ** 2
                link = (abs(xx - ex) < W / 40) & (yy > ey)
                masks[t, v] = disc | link
                frame[masks[t, v]] = (40, 40, 45)
                images[t, v] = frame.astype(np.uint8)

        poses = np.zeros((L, N, 7), np.float32)
        poses[:, :, :2] = blocks * 0.4 - 0.2
        poses[:, :, 3] = 1.0
        f = 0.9 * W
        K = np.array([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])
        extrinsics = np.tile(np.eye(4), (V, 1, 1))
        extrinsics[:, 2, 3] = 1.0 + 0.1 * np.arange(V)
        return Episode(
            images=images,
            masks=masks,
            depth=np.where(masks, 0.8, 1.0).astype(np.float32) if self.depth else None,
            ee_pose=ee_pose,
            ee_state=ee_state,
            joints=rng.uniform(-1.0, 1.0, (L, self.joints)).astype(np.float32),
            gripper=ee_state[:, 4].copy(),
            actions=actions,
            object_poses=poses,
            robot=self.robot,
            variant=self.variant,
            seed=seed,
            camera_names=self.views,
            intrinsics=np.tile(K, (V, 1, 1)),
            extrinsics=extrinsics,
            task=self.task,
        )
