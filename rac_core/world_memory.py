"""World memory: the latest colour seen of every world pixel, per camera view.

Knowing which pixels are the robot gives a world model more than a set of pixels to ignore. Where
the arm stands now, the table behind it was usually visible earlier in the episode, when the arm
was elsewhere, and on a static table most of it still shows the colour last seen. A model given
one context frame cannot know those pixels; a static camera's earlier frames and their robot masks
do (benchmarks/RESULTS.md, "World memory", measures how many and how well). The robot-aware world
model uses the memory to fill the pixels its predictions uncover (``world_memory`` of the ``ra``
kind); the controller keeps one per episode.

A ``margin`` leaves out the pixels next to the robot, whose anti-aliased colour blends the robot's
into the table's; on the simulated push data keeping them predicted better (``MEMORY_MARGIN`` 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rac_core.images import grow_masks, to_model

__all__ = ["MEMORY_MARGIN", "WorldMemory"]

MEMORY_MARGIN = 0
"""Pixels next to the robot left out of the memory by default (0: every world pixel is remembered)."""


@dataclass(frozen=True)
class WorldMemory:
    """The latest world colour seen at each pixel of V views.

    Attributes:
        colours: [V, 3, H, W] float in [0, 1]; zero where nothing was seen.
        known: [V, H, W] bool, True where a colour was seen.
    """

    colours: torch.Tensor
    known: torch.Tensor

    def __post_init__(self) -> None:
        c, k = self.colours, self.known
        if c.ndim != 4 or c.shape[1] != 3 or k.dtype != torch.bool or tuple(k.shape) != (c.shape[0], *c.shape[2:]):
            raise ValueError(f"world memory needs colours [V, 3, H, W] and bool known [V, H, W], got {tuple(c.shape)} and {k.dtype} {tuple(k.shape)}")

    @classmethod
    def empty(cls, views: int, height: int, width: int, device: str | torch.device = "cpu") -> "WorldMemory":
        """A memory that has seen nothing yet."""
        return cls(torch.zeros(views, 3, height, width, device=device), torch.zeros(views, height, width, dtype=torch.bool, device=device))

    @classmethod
    def from_frames(cls, images: torch.Tensor, robot_masks: torch.Tensor, margin: int = MEMORY_MARGIN) -> "WorldMemory":
        """The memory after seeing T frames in order (the latest sighting of a pixel wins).

        Args:
            images: [T, V, H, W, 3] uint8.
            robot_masks: [T, V, H, W] bool.
            margin: see :data:`MEMORY_MARGIN`.
        """
        if images.ndim != 5 or tuple(robot_masks.shape) != tuple(images.shape[:4]):
            raise ValueError(f"need images [T, V, H, W, 3] and robot masks [T, V, H, W], got {tuple(images.shape)} and {tuple(robot_masks.shape)}")
        visible = ~grow_masks(robot_masks.bool(), margin)  # [T, V, H, W]
        steps = torch.arange(1, images.shape[0] + 1, device=images.device).view(-1, 1, 1, 1)
        latest = (visible * steps).amax(0)  # [V, H, W]: 1 + the last frame that saw the pixel, 0 if none
        frames = to_model(images)  # [T, V, 3, H, W]
        index = (latest - 1).clamp(min=0)[None, :, None].expand(1, -1, 3, -1, -1)
        known = latest > 0
        colours = frames.gather(0, index)[0] * known[:, None]
        return cls(colours, known)

    @property
    def views(self) -> int:
        return int(self.colours.shape[0])

    def view(self, v: int) -> "WorldMemory":
        """The memory of view ``v`` alone (V = 1)."""
        return WorldMemory(self.colours[v : v + 1], self.known[v : v + 1])

    def fill(self, images: torch.Tensor, hidden: torch.Tensor, what: str = "world memory") -> tuple[torch.Tensor, torch.Tensor]:
        """Hidden pixels of ``images [V, 3, H, W]`` (float) filled with their remembered colour:
        (the filled images, ``hidden [V, H, W]`` bool left where nothing is remembered).

        Raises:
            ValueError: the memory's [V, H, W] is not that of ``hidden`` (``what`` names the memory).
        """
        if tuple(self.known.shape) != tuple(hidden.shape):
            raise ValueError(f"{what} holds [V, H, W] = {list(self.known.shape)}, expected {list(hidden.shape)}")
        remembered = hidden & self.known.to(hidden.device)
        filled = torch.where(remembered.unsqueeze(1), self.colours.to(images), images)
        return filled, hidden & ~remembered

    def update(self, images: torch.Tensor, robot_masks: torch.Tensor, margin: int = MEMORY_MARGIN) -> "WorldMemory":
        """The memory after one more frame: ``images`` [V, H, W, 3] uint8 with ``robot_masks`` [V, H, W] bool."""
        if tuple(images.shape[:-1]) != (self.views, *self.colours.shape[2:]) or tuple(robot_masks.shape) != tuple(images.shape[:-1]):
            raise ValueError(
                f"a frame for this memory needs images [V, H, W, 3] and masks [V, H, W] with V, H, W = "
                f"{self.views}, {self.colours.shape[2]}, {self.colours.shape[3]}; got {tuple(images.shape)} and {tuple(robot_masks.shape)}"
            )
        device = self.colours.device
        visible = ~grow_masks(robot_masks.to(device).bool(), margin)
        colours = torch.where(visible[:, None], to_model(images.to(device)), self.colours)
        return WorldMemory(colours, self.known | visible)
