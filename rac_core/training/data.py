"""Training data: the sample contract, mixing several robots' datasets, and a resumable sampler.

A sample is a dict of tensors for one subsequence of T + 1 frames from one camera view::

    images   uint8   [T+1, H, W, 3]
    masks    bool    [T+1, H, W]      robot pixels
    states   float32 [T+1, 5]         normalised end-effector state (x, y, z, yaw, gripper)
    actions  float32 [T, A]           action t takes frame t to t+1

The default collate stacks samples to ``[N, T+1, ...]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Mapping, Sequence

import torch
from torch.utils.data import ConcatDataset, Dataset

from rac_core.images import to_model
from rac_core.world_models.svg import STATE_DIM

__all__ = ["SampleInfo", "inspect_sample", "mix_datasets", "EpochBatchSampler", "Batch", "to_batch"]

_KEYS = ("images", "masks", "states", "actions")


@dataclass(frozen=True)
class SampleInfo:
    """Sizes read off one sample.

    Attributes:
        image_size: (W, H).
        steps: T, the number of transitions (frames - 1).
        action_dim: A.
    """

    image_size: tuple[int, int]
    steps: int
    action_dim: int


def inspect_sample(sample: Mapping[str, torch.Tensor], where: str = "sample") -> SampleInfo:
    """Check one sample against the contract above and return its sizes.

    Raises:
        ValueError: a key is missing or a tensor has the wrong dtype or shape, naming ``where``.
    """
    missing = [k for k in _KEYS if k not in sample]
    if missing:
        raise ValueError(f"{where} lacks key(s) {', '.join(missing)}; a training sample needs {', '.join(_KEYS)}")
    images, masks, states, actions = (sample[k] for k in _KEYS)
    if images.dtype != torch.uint8 or images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"{where}: images must be uint8 [T+1, H, W, 3], got {images.dtype} {tuple(images.shape)}")
    frames, height, width = images.shape[:3]
    if frames < 2:
        raise ValueError(f"{where}: need at least 2 frames, got {frames}")
    if masks.dtype != torch.bool or tuple(masks.shape) != (frames, height, width):
        raise ValueError(f"{where}: masks must be bool {[frames, height, width]}, got {masks.dtype} {tuple(masks.shape)}")
    if not states.is_floating_point() or tuple(states.shape) != (frames, STATE_DIM):
        raise ValueError(f"{where}: states must be float {[frames, STATE_DIM]}, got {states.dtype} {tuple(states.shape)}")
    if not actions.is_floating_point() or actions.ndim != 2 or actions.shape[0] != frames - 1:
        raise ValueError(f"{where}: actions must be float [{frames - 1}, A], got {actions.dtype} {tuple(actions.shape)}")
    return SampleInfo(image_size=(int(width), int(height)), steps=int(frames - 1), action_dim=int(actions.shape[1]))


def mix_datasets(datasets: Sequence[Dataset], weights: Sequence[float] | None = None) -> tuple[Dataset, torch.Tensor | None, SampleInfo]:
    """Concatenate several datasets (e.g. one per robot) into one training set.

    Args:
        datasets: at least one; their samples must agree in image size, length and action size.
        weights: optional share of each dataset in the drawn samples (relative, any positive
            scale); None draws every sample once per epoch, so larger datasets dominate.

    Returns:
        The concatenated dataset, per-sample draw weights (None without ``weights``) and the
        shared :class:`SampleInfo`.
    """
    if not datasets:
        raise ValueError("train needs at least one dataset")
    infos = []
    for i, dataset in enumerate(datasets):
        if len(dataset) == 0:
            raise ValueError(f"dataset {i} ({type(dataset).__name__}) is empty")
        infos.append(inspect_sample(dataset[0], f"dataset {i} sample 0"))
    for i, info in enumerate(infos[1:], 1):
        if info != infos[0]:
            raise ValueError(f"dataset {i} has samples {info} but dataset 0 has {infos[0]}; mixed datasets must agree")
    mixed = datasets[0] if len(datasets) == 1 else ConcatDataset(list(datasets))
    if weights is None:
        return mixed, None, infos[0]
    if len(weights) != len(datasets) or any(w <= 0 for w in weights):
        raise ValueError(f"dataset_weights must be {len(datasets)} positive numbers (one per dataset), got {list(weights)}")
    per_sample = torch.cat([torch.full((len(d),), float(w) / len(d), dtype=torch.float64) for d, w in zip(datasets, weights)])
    return mixed, per_sample, infos[0]


class EpochBatchSampler:
    """Batches of indices forever, a pure function of (seed, global batch number): resumable and shardable.

    Epoch e is a permutation of the dataset seeded by ``(seed, e)`` (or, with ``weights``, as many
    weighted draws with replacement), cut into batches of ``batch_size`` (a last partial batch is
    dropped). Replica ``rank`` of ``world_size`` takes global batches ``step * world_size + rank``,
    as torch's DistributedSampler shards an epoch; unlike it, iteration can start at any step, so a
    resumed run sees exactly the batches the interrupted one would have.
    """

    def __init__(
        self,
        size: int,
        batch_size: int,
        *,
        seed: int,
        rank: int = 0,
        world_size: int = 1,
        start_step: int = 0,
        weights: torch.Tensor | None = None,
    ) -> None:
        if batch_size < 1 or size < batch_size:
            raise ValueError(f"the training set has {size} samples, fewer than one batch of {batch_size}")
        if weights is not None and weights.shape != (size,):
            raise ValueError(f"weights must be [{size}], got {tuple(weights.shape)}")
        self.size, self.batch_size, self.seed = size, batch_size, seed
        self.rank, self.world_size, self.start_step = rank, world_size, start_step
        self.weights = weights
        self.batches_per_epoch = size // batch_size

    def _epoch(self, epoch: int) -> torch.Tensor:
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        if self.weights is None:
            return torch.randperm(self.size, generator=generator)
        return torch.multinomial(self.weights, self.size, replacement=True, generator=generator)

    def __iter__(self) -> Iterator[list[int]]:
        step, epoch, order = self.start_step, -1, torch.empty(0, dtype=torch.long)
        while True:
            batch = step * self.world_size + self.rank
            if batch // self.batches_per_epoch != epoch:
                epoch = batch // self.batches_per_epoch
                order = self._epoch(epoch)
            first = (batch % self.batches_per_epoch) * self.batch_size
            yield order[first : first + self.batch_size].tolist()
            step += 1


@dataclass
class Batch:
    """One training batch on the training device.

    Attributes:
        images: [N, T+1, 3, H, W] float in [0, 1].
        masks: [N, T+1, H, W] bool.
        states: [N, T+1, 5] float.
        actions: [N, T, A] float.
    """

    images: torch.Tensor
    masks: torch.Tensor
    states: torch.Tensor
    actions: torch.Tensor


def to_batch(batch: Mapping[str, torch.Tensor], device: torch.device) -> Batch:
    """Collated sample dict -> :class:`Batch` on ``device`` (images converted to model convention)."""
    return Batch(
        images=to_model(batch["images"].to(device, non_blocking=True)),
        masks=batch["masks"].to(device, non_blocking=True),
        states=batch["states"].to(device, torch.float32, non_blocking=True),
        actions=batch["actions"].to(device, torch.float32, non_blocking=True),
    )
