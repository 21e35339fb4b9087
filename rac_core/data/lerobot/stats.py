"""The feature statistics of ``meta/stats.json``, accumulated one episode at a time.

LeRobot normalises policy inputs with them: per feature ``min``, ``max``, ``mean``, ``std``, ``count`` and the
quantiles ``q01``, ``q10``, ``q50``, ``q90``, ``q99``. Vectors get one value per column ([D]); images and
videos one per channel, in [0, 1] ([C, 1, 1]). As in LeRobot, min, max, mean and std are exact over all
frames and the quantiles are the frame-count-weighted mean of each episode's quantiles.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["FeatureStats"]

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


class FeatureStats:
    """Statistics of one feature over the episodes :meth:`add` was given.

    Args:
        image: the values are images uint8 [L, H, W, C]: per-channel statistics of the pixels / 255.
    """

    def __init__(self, image: bool = False) -> None:
        self.image = image
        self._count = 0  # frames
        self._n = 0  # values per statistic (frames, or frames x pixels for images)
        self._sum: np.ndarray | None = None
        self._sum_sq: np.ndarray | None = None
        self._min: np.ndarray | None = None
        self._max: np.ndarray | None = None
        self._quantiles: dict[str, np.ndarray] = {}

    def add(self, values: np.ndarray) -> None:
        """One episode's values: [L, D] (vectors) or uint8 [L, H, W, C] (images)."""
        frames = values.shape[0]
        flat = values.reshape(-1, values.shape[-1]).astype(np.float64) / 255.0 if self.image else values.reshape(frames, -1).astype(np.float64)
        sums, sums_sq = flat.sum(axis=0), np.square(flat).sum(axis=0)
        lows, highs = flat.min(axis=0), flat.max(axis=0)
        quantiles = np.quantile(flat, list(QUANTILES.values()), axis=0)
        if self._sum is None:
            self._sum, self._sum_sq, self._min, self._max = sums, sums_sq, lows, highs
            self._quantiles = {name: quantiles[i] * frames for i, name in enumerate(QUANTILES)}
        else:
            assert self._sum_sq is not None and self._min is not None and self._max is not None
            self._sum += sums
            self._sum_sq += sums_sq
            self._min, self._max = np.minimum(self._min, lows), np.maximum(self._max, highs)
            for i, name in enumerate(QUANTILES):
                self._quantiles[name] += quantiles[i] * frames
        self._count += frames
        self._n += flat.shape[0]

    def result(self) -> dict[str, Any]:
        """The statistics as JSON lists: [D] per vector column, [C, 1, 1] per image channel; ``count`` [1]."""
        assert self._sum is not None and self._sum_sq is not None and self._min is not None and self._max is not None
        mean = self._sum / self._n
        std = np.sqrt(np.maximum(self._sum_sq / self._n - np.square(mean), 0.0))
        stats = {"min": self._min, "max": self._max, "mean": mean, "std": std}
        stats.update({name: total / self._count for name, total in self._quantiles.items()})
        shape = (-1, 1, 1) if self.image else (-1,)
        out: dict[str, Any] = {name: value.reshape(shape).tolist() for name, value in stats.items()}
        out["count"] = [self._count]
        return out
