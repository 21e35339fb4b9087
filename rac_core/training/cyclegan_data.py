"""The data side of CycleGAN training: one robot per domain, unpaired single frames, the image pool."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from rac_core.data import SequenceDataset, read_shard_infos
from rac_core.images import to_model

__all__ = ["DomainError", "Frames", "ImagePool", "describe_robots", "domain_robot", "held_out", "spread"]


class DomainError(ValueError):
    """A dataset folder cannot serve as one CycleGAN domain (no shards, or several robots)."""


def domain_robot(folder: str | Path, domain: str) -> str:
    """The one robot the shards under ``folder`` record.

    Raises:
        DomainError: no readable shard, or shards of several robots (naming them and a shard of each).
    """
    infos = read_shard_infos(folder)
    if not infos:
        raise DomainError(f"--data {folder} (domain {domain}): no readable dataset shards")
    robots: dict[str, Path] = {}
    for info in infos:
        robots.setdefault(info.robot, info.path)
    if len(robots) > 1:
        shown = ", ".join(f"{robot} ({path.name})" for robot, path in sorted(robots.items()))
        raise DomainError(f"--data {folder} (domain {domain}) holds episodes of {len(robots)} robots: {shown}; a CycleGAN domain is one robot")
    return next(iter(robots))


class ImagePool:
    """The history of generated images a discriminator is shown (Shrivastava et al. 2017, as in CycleGAN).

    Until it is full every fake is kept and passed on; after that each fake is, with probability
    1/2, swapped for a stored one (which it replaces) and otherwise passed on as it is.
    """

    def __init__(self, size: int, images: torch.Tensor | None = None) -> None:
        self.size = size
        self.images: list[torch.Tensor] = [] if images is None else list(images)

    def query(self, fakes: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """``fakes [N, 3, H, W]`` -> the ``[N, 3, H, W]`` batch for the discriminator (detached)."""
        if self.size == 0:
            return fakes.detach()
        out = []
        for fake in fakes.detach():
            if len(self.images) < self.size:
                self.images.append(fake.clone())
                out.append(fake)
            elif float(torch.rand((), generator=generator)) < 0.5:
                slot = int(torch.randint(self.size, (), generator=generator))
                out.append(self.images[slot])
                self.images[slot] = fake.clone()
            else:
                out.append(fake)
        return torch.stack(out)

    def state(self, like: torch.Tensor) -> torch.Tensor:
        """The stored images as one ``[n, 3, H, W]`` CPU tensor (``like`` gives the shape when empty)."""
        if not self.images:
            return like.new_zeros((0, *like.shape[1:])).cpu()
        return torch.stack(self.images).cpu()


class Frames:
    """Single frames of view 0 of one folder: images ``[N, 3, H, W]`` in [0, 1] and masks ``[N, H, W]``."""

    def __init__(self, folder: Path, split: str, val_fraction: float, seed: int) -> None:
        self.dataset = SequenceDataset(folder, n_past=1, n_future=0, view=0, split=split, val_fraction=val_fraction, seed=seed)

    def __len__(self) -> int:
        return len(self.dataset)

    def take(self, indices: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        samples = [self.dataset[i] for i in indices]
        images = to_model(torch.stack([s["images"][0] for s in samples]))
        masks = torch.stack([s["masks"][0] for s in samples]).bool()
        return images, masks


def held_out(folder: Path, val_fraction: float, seed: int) -> Frames | None:
    """The validation split's frames, or None when no episode of the folder fell into it."""
    try:
        return Frames(folder, "val", val_fraction, seed)
    except ValueError:  # no episode of the folder fell into the validation split
        return None


def spread(length: int, count: int) -> list[int]:
    """Up to ``count`` indices spread evenly over ``range(length)``."""
    if length <= count:
        return list(range(length))
    return torch.linspace(0, length - 1, count).round().long().tolist()


def describe_robots(robots: dict[str, Any]) -> str:
    """``A (translated, test-time robot): franka -> B (look, train-time robot): so101``, for messages."""
    return f"A (translated, test-time robot): {robots['a']} -> B (look, train-time robot): {robots['b']}"
