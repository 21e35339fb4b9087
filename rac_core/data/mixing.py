"""Several datasets in one (multi-robot training), sampled with chosen weights."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import torch
from torch.utils.data import ConcatDataset, Sampler

from rac_core.data.dataset import SequenceDataset

__all__ = ["MixedDataset", "MixtureSampler"]


class MixedDataset(ConcatDataset):
    """The concatenation of datasets whose samples collate together, with a sampling weight per dataset.

    Indexing is that of :class:`torch.utils.data.ConcatDataset`. Iterating with a plain (shuffling)
    sampler draws each sample equally often, so big datasets dominate; :meth:`sampler` draws dataset k
    with probability ``weights[k] / sum(weights)`` and a uniform sample within it, e.g. to give a
    1k-episode robot as much weight as an 80k-episode one::

        mixed = MixedDataset([widowx, robonet], weights=[1.0, 1.0])
        loader = DataLoader(mixed, batch_size=16, sampler=mixed.sampler(), num_workers=4)

    Args:
        datasets: datasets with the same sequence length, image size and action_dims.
        weights: one positive weight per dataset; None weights each by its size (uniform over samples).

    Raises:
        ValueError: empty or incompatible datasets (naming which), or invalid weights.
    """

    def __init__(self, datasets: Sequence[SequenceDataset], weights: Sequence[float] | None = None) -> None:
        if not datasets:
            raise ValueError("MixedDataset needs at least one dataset")
        first = datasets[0]
        for k, ds in enumerate(datasets[1:], start=1):
            for attr in ("sequence_length", "image_size", "action_dims"):
                if getattr(ds, attr) != getattr(first, attr):
                    raise ValueError(
                        f"dataset {k} has {attr} {getattr(ds, attr)}, but dataset 0 has {getattr(first, attr)}; "
                        "mixed samples must collate into one batch"
                    )
        super().__init__(datasets)
        self._sizes = [len(ds) for ds in datasets]
        chosen = [float(s) for s in self._sizes] if weights is None else [float(w) for w in weights]
        if len(chosen) != len(datasets) or not all(math.isfinite(w) and w > 0 for w in chosen):
            raise ValueError(f"need one positive, finite weight per dataset ({len(datasets)}), got {list(weights or [])}")
        self.weights: tuple[float, ...] = tuple(w / sum(chosen) for w in chosen)
        """Probability of drawing each dataset, summing to 1."""

    def sampler(self, num_samples: int | None = None, seed: int = 0) -> MixtureSampler:
        """A sampler drawing ``num_samples`` (default ``len(self)``) indices per epoch by :attr:`weights`."""
        return MixtureSampler(self._sizes, self.weights, num_samples or len(self), seed)


class MixtureSampler(Sampler[int]):
    """Indices into a concatenation of datasets of ``sizes``: dataset k with probability ``weights[k]``.

    Draws with replacement; the sequence depends only on ``seed`` and the epoch (call :meth:`set_epoch`
    before each epoch for fresh draws). Memory is O(num_samples), not O(len(dataset)).
    """

    def __init__(self, sizes: Sequence[int], weights: Sequence[float], num_samples: int, seed: int = 0) -> None:
        if len(sizes) != len(weights) or num_samples < 1:
            raise ValueError(f"need one weight per dataset and num_samples >= 1, got {len(sizes)} sizes, {len(weights)} weights, {num_samples}")
        self._sizes = torch.tensor(list(sizes), dtype=torch.int64)
        self._offsets = torch.cumsum(self._sizes, 0) - self._sizes
        self._weights = torch.tensor(list(weights), dtype=torch.float64)
        self.num_samples = num_samples
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self) -> Iterator[int]:
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
        which = torch.multinomial(self._weights, self.num_samples, replacement=True, generator=g)
        local = (torch.rand(self.num_samples, generator=g, dtype=torch.float64) * self._sizes[which]).long()
        return iter((self._offsets[which] + local).tolist())
