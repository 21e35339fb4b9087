"""A procedurally generated push scene for world-model tests: a robot blob pushes a coloured block.

The robot is a grey disc (the end effector) on an arm reaching in from the bottom edge; its mask and
position are known exactly. When the disc touches the block, the block moves with the action. Every
sample is a pure function of its index, as the trainer's resume guarantee requires.
"""

from __future__ import annotations

import torch
from torch.utils.data import Dataset

WIDTH, HEIGHT = 64, 48
RADIUS = 5
BLOCK = 4  # half size in pixels


class PushScenes(Dataset):
    """``size`` subsequences of ``steps + 1`` frames in the training sample format.

    Args:
        size: number of samples.
        steps: transitions per sample (T).
        seed: varies the scenes.
        robot_colour: RGB of the robot in [0, 255] (different "robots" look different).
        arm_width: half width of the arm in pixels.
    """

    def __init__(self, size: int = 64, steps: int = 5, seed: int = 0, robot_colour: tuple[int, int, int] = (128, 128, 128), arm_width: int = 2) -> None:
        self.samples = [self._make(seed * 100_003 + i, steps, robot_colour, arm_width) for i in range(size)]

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return self.samples[index]

    @staticmethod
    def _make(seed: int, steps: int, colour: tuple[int, int, int], arm_width: int) -> dict[str, torch.Tensor]:
        g = torch.Generator().manual_seed(seed)
        ys, xs = torch.meshgrid(torch.arange(HEIGHT, dtype=torch.float32), torch.arange(WIDTH, dtype=torch.float32), indexing="ij")
        block = torch.tensor([20.0, 24.0]) + torch.rand(2, generator=g) * torch.tensor([24.0, 12.0])  # (x, y)
        # Start the effector just below or beside the block so most sequences push it.
        robot = block + torch.tensor([0.0, RADIUS + BLOCK + 1.0]) + (torch.rand(2, generator=g) - 0.5) * 6.0
        direction = block - robot
        direction = direction / direction.norm().clamp_min(1e-6)
        actions = direction * 2.5 + torch.randn(steps, 2, generator=g) * 0.8  # pixels per step
        block_colour = torch.tensor([200.0, 40.0, 40.0]) if seed % 2 else torch.tensor([40.0, 60.0, 200.0])
        images, masks, states = [], [], []
        for t in range(steps + 1):
            image = torch.empty(3, HEIGHT, WIDTH)
            image[0], image[1], image[2] = 180.0 + 0.3 * xs, 170.0 + 0.2 * ys, 150.0  # table gradient
            inside = ((xs - block[0]).abs() <= BLOCK) & ((ys - block[1]).abs() <= BLOCK)
            image[:, inside] = block_colour[:, None]
            disc = (xs - robot[0]) ** 2 + (ys - robot[1]) ** 2 <= RADIUS**2
            arm = ((xs - robot[0]).abs() <= arm_width) & (ys >= robot[1])
            mask = disc | arm
            image[:, mask] = torch.tensor(colour, dtype=torch.float32)[:, None]
            images.append(image.clamp(0, 255).round().to(torch.uint8).permute(1, 2, 0))
            masks.append(mask)
            states.append(torch.tensor([robot[0] / WIDTH, robot[1] / HEIGHT, 0.5, 0.0, 0.0]))
            if t == steps:
                break
            robot = (robot + actions[t]).clamp(torch.tensor([RADIUS, RADIUS]), torch.tensor([WIDTH - RADIUS - 1.0, HEIGHT - RADIUS - 1.0]))
            gap = (block - robot).abs().max()
            if gap <= RADIUS + BLOCK:  # contact: the block is carried along with the push
                block = block + actions[t]
        return {
            "images": torch.stack(images),
            "masks": torch.stack(masks),
            "states": torch.stack(states).to(torch.float32),
            "actions": (actions / 10.0).to(torch.float32),
        }


TINY = dict(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4)
"""Backbone sizes small enough for training tests to take a fraction of a second per step."""
