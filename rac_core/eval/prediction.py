"""Prediction evaluation (the paper's Table 1): models x datasets, mean +- std of world PSNR / SSIM.

Each model rolls out every subsequence of every dataset from its first frame, given the recorded
actions, robot masks and states (the future robot inputs a robot model P_r would supply). Scores
average the predicted steps; stochastic models are scored best-of-K samples, each metric
separately. Outputs in ``out_dir``::

    prediction.json      every score (mean, std, count) and the settings
    prediction.md        one table per metric: rows models, columns datasets
    grids/<dataset>_<i>.png   truth, robot masks and each model's best prediction, for a few sequences
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Protocol, runtime_checkable

import torch
from torch.utils.data import DataLoader, Dataset

from rac_core.eval.metrics import METRICS, prediction_metrics
from rac_core.images import to_model, to_uint8
from rac_core.io import atomic_write_bytes, atomic_write_text, encode_png
from rac_core.training.data import inspect_sample
from rac_core.training.visuals import image_grid, mask_frames

__all__ = ["SequencePredictor", "Score", "PredictionResults", "evaluate_prediction"]

_LABELS = {
    "world_psnr": "World PSNR (dB), world pixels only",
    "world_ssim": "World SSIM, world pixels only",
    "zeroed_psnr": "PSNR (dB), robot zeroed, whole image (paper's metric)",
    "zeroed_ssim": "SSIM, robot zeroed, whole image (paper's metric)",
}


@runtime_checkable
class SequencePredictor(Protocol):
    """A model that can roll out recorded sequences, e.g. :class:`~rac_core.world_models.learned.LearnedWorldModel`.

    Attributes:
        stochastic: True when ``sample=True`` draws different futures (best-of-K applies).
    """

    stochastic: bool

    def predict_sequences(
        self,
        start: torch.Tensor,
        actions: torch.Tensor,
        masks: torch.Tensor | None,
        states: torch.Tensor | None,
        *,
        sample: bool,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Frames [N, T, 3, H, W] from start frames [N, 3, H, W], actions [N, T, A], masks [N, T+1, H, W], states [N, T+1, 5]."""
        ...


def world_memory_for(model: SequencePredictor, batch: Mapping[str, Any], device: torch.device) -> dict[str, Any]:
    """Extra ``predict_sequences`` arguments for ``model``: ``{"memory": (colours [N, 3, H, W], known [N, H, W])}``
    from the batch for a model that fills from one (``world_memory``), else none (predictors without
    the argument keep working)."""
    if not getattr(model, "world_memory", False):
        return {}
    if "memory_colours" not in batch:
        raise ValueError("a model with world_memory needs datasets made with SequenceDataset(world_memory=True)")
    return {"memory": (batch["memory_colours"].to(device), batch["memory_known"].to(device))}


@dataclass(frozen=True)
class Score:
    """Mean, standard deviation and number of sequences of one metric."""

    mean: float
    std: float
    count: int

    def __str__(self) -> str:
        return f"{self.mean:.3f} ± {self.std:.3f}" if self.count else "n/a"


@dataclass
class PredictionResults:
    """Scores of every model on every dataset.

    Attributes:
        scores: metric -> model -> dataset -> :class:`Score`.
        samples: K of best-of-K.
        sequences: dataset -> number of sequences scored.
    """

    scores: dict[str, dict[str, dict[str, Score]]]
    samples: int
    sequences: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "samples": self.samples,
            "sequences": self.sequences,
            "scores": {
                metric: {model: {ds: vars(score) for ds, score in per_ds.items()} for model, per_ds in per_model.items()}
                for metric, per_model in self.scores.items()
            },
        }

    def to_markdown(self) -> str:
        datasets = list(self.sequences)
        lines = [f"# Prediction results (best of {self.samples}, mean ± std over sequences)", ""]
        for metric, per_model in self.scores.items():
            lines += [f"## {_LABELS.get(metric, metric)}", "", "| model | " + " | ".join(datasets) + " |", "|---" * (len(datasets) + 1) + "|"]
            for model, per_ds in per_model.items():
                lines.append(f"| {model} | " + " | ".join(str(per_ds[d]) for d in datasets) + " |")
            lines.append("")
        return "\n".join(lines)


def evaluate_prediction(
    models: Mapping[str, SequencePredictor],
    datasets: Mapping[str, Dataset],
    out_dir: str | Path | None = None,
    *,
    samples: int = 3,
    batch_size: int = 32,
    max_sequences: int | None = None,
    grids: int = 4,
    seed: int = 0,
    device: str | torch.device = "cpu",
) -> PredictionResults:
    """Score every model on every dataset and (with ``out_dir``) write JSON, Markdown and PNG grids.

    Args:
        models: name -> model (row of the table).
        datasets: name -> dataset of training-format samples (column of the table).
        out_dir: where to write ``prediction.json``, ``prediction.md`` and ``grids/``.
        samples: K for stochastic models (1: one prior-mean rollout).
        batch_size: sequences per rollout batch.
        max_sequences: score at most this many sequences per dataset (the first ones).
        grids: sequences per dataset drawn as PNG grids.
        seed: seeds the sampled futures.
        device: where rollouts run (the models' device).
    """
    if samples < 1:
        raise ValueError(f"samples must be at least 1, got {samples}")
    if not models or not datasets:
        raise ValueError("evaluate_prediction needs at least one model and one dataset")
    device = torch.device(device)
    scores: dict[str, dict[str, dict[str, Score]]] = {m: {name: {} for name in models} for m in METRICS}
    counts: dict[str, int] = {}
    out = None if out_dir is None else Path(out_dir)
    for ds_name, dataset in datasets.items():
        inspect_sample(dataset[0], f"dataset {ds_name!r} sample 0")
        size = len(dataset) if max_sequences is None else min(len(dataset), max_sequences)
        subset = torch.utils.data.Subset(dataset, range(size))
        per_model: dict[str, dict[str, list[torch.Tensor]]] = {name: {m: [] for m in METRICS} for name in models}
        drawn: list[list[torch.Tensor]] = []
        for batch in DataLoader(subset, batch_size=batch_size, shuffle=False):
            images = to_model(batch["images"]).to(device)
            masks = batch["masks"].to(device)
            states = batch["states"].to(device, torch.float32)
            actions = batch["actions"].to(device, torch.float32)
            rows = _grid_rows(images, masks, grids - len(drawn))
            for name, model in models.items():
                generator = torch.Generator(device).manual_seed(seed)
                best, frames = _best_of(model, images, actions, masks, states, samples, generator, world_memory_for(model, batch, device))
                for metric in METRICS:
                    per_model[name][metric].append(best[metric])
                for row, frame in zip(rows, frames):
                    row.append(frame)
            drawn += rows
        counts[ds_name] = size
        for name in models:
            for metric in METRICS:
                values = torch.cat(per_model[name][metric])
                values = values[~values.isnan()]
                std = float(values.std()) if values.numel() > 1 else 0.0
                mean = float(values.mean()) if values.numel() else math.nan
                scores[metric][name][ds_name] = Score(mean, std, int(values.numel()))
        if out is not None:
            for i, row in enumerate(drawn):
                _write_png(out / "grids" / f"{ds_name}_{i:02d}.png", image_grid(row))
    results = PredictionResults(scores=scores, samples=samples, sequences=counts)
    if out is not None:
        atomic_write_text(out / "prediction.json", json.dumps(results.to_dict(), indent=2) + "\n")
        atomic_write_text(out / "prediction.md", results.to_markdown())
    return results


def _best_of(
    model: SequencePredictor,
    images: torch.Tensor,
    actions: torch.Tensor,
    masks: torch.Tensor,
    states: torch.Tensor,
    samples: int,
    generator: torch.Generator,
    extra: Mapping[str, Any] | None = None,
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Per sequence, the best value of each metric over K rollouts, and the frames of the best world-PSNR
    rollout; ``extra``: further ``predict_sequences`` arguments (:func:`world_memory_for`)."""
    stochastic = model.stochastic and samples > 1
    best: dict[str, torch.Tensor] = {}
    best_frames = None
    for _ in range(samples if stochastic else 1):
        frames = model.predict_sequences(images[:, 0], actions, masks, states, sample=stochastic, generator=generator, **(extra or {})).to(images.device)
        scores = prediction_metrics(frames.float(), images[:, 1:], masks[:, 1:])
        if not best:
            best, best_frames = scores, frames
            continue
        better = scores["world_psnr"] > best["world_psnr"]
        best_frames = torch.where(better[:, None, None, None, None], frames, best_frames)
        best = {m: torch.fmax(best[m], scores[m]) for m in METRICS}
    return best, best_frames


def _grid_rows(images: torch.Tensor, masks: torch.Tensor, count: int) -> list[list[torch.Tensor]]:
    """Start rows (truth, masks) of the first ``count`` sequences of a batch; models append theirs."""
    return [[images[i], mask_frames(masks[i])] for i in range(min(max(count, 0), images.shape[0]))]


def _write_png(path: Path, grid: torch.Tensor) -> None:
    atomic_write_bytes(path, encode_png(to_uint8(grid).numpy()))
