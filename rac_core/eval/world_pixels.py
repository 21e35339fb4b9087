"""Where world-pixel prediction error comes from: PSNR over subsets of the world pixels.

A robot-agnostic world model should predict the world equally well whichever robot moves in it.
The world PSNR of :mod:`rac_core.eval.prediction` mixes pixels of very different difficulty, so
this breakdown scores each prediction on five subsets of a target frame's world pixels:

* ``world``: every world pixel of the target (the prediction table's world PSNR);
* ``seen``: world in the target and in the start frame: visible when the prediction starts, so
  predictable in principle (a static one only needs copying);
* ``disoccluded``: world in the target but robot in the start frame: hidden behind the robot
  when the prediction starts, so no model given one context frame can know them, and a larger
  robot uncovers more of them;
* ``near``: ``seen`` pixels within ``margin`` pixels of the robot in either frame: where
  anti-aliased mask borders blend the robot's colour into world pixels, and where the hand
  touches things;
* ``away``: the other ``seen`` pixels, more than ``margin`` pixels from the robot in both frames;
* ``moved``: the ``away`` pixels whose true colour changes from the start frame to the target
  (:func:`rac_core.images.moving_world_pixels`): where an object moves, so what a model gets right
  there is the world's dynamics, pushes included, rather than its appearance. A model that predicts
  no motion scores what copying the start frame scores on them.

Mean PSNR per set says how hard a set is; where a model's error comes from is each set's share of
the squared error summed over all world pixels (``error_share``), since a set covering 3 % of the
image at 18 dB can outweigh one covering 70 % at 45 dB.

Beside the learned models, :class:`CopyStart` predicts the start frame for every step: what "no
change" scores, the floor a world model must beat on the pixels that do not move.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import DataLoader, Dataset, Subset

from rac_core.eval.metrics import psnr
from rac_core.eval.prediction import SequencePredictor, world_memory_for
from rac_core.images import grow_masks, moving_world_pixels, to_model
from rac_core.io import atomic_write_text

__all__ = ["PIXEL_SETS", "CopyStart", "WorldPixelResults", "pixel_sets", "world_pixel_breakdown"]

PIXEL_SETS = ("world", "seen", "disoccluded", "near", "away", "moved")


class CopyStart:
    """The no-change baseline: every predicted frame is the start frame."""

    stochastic = False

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
        """[N, T, 3, H, W]: ``start`` [N, 3, H, W] repeated for the T steps of ``actions`` [N, T, A]."""
        return start[:, None].expand(-1, actions.shape[1], -1, -1, -1)


def pixel_sets(masks: torch.Tensor, margin: int = 2, images: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """The pixel subsets of :data:`PIXEL_SETS` for every predicted frame.

    Args:
        masks: [N, T+1, H, W] bool robot masks, start frame first.
        margin: pixels from the robot that make a seen pixel ``near`` rather than ``away`` (a
            square neighbourhood, >= 0).
        images: [N, T+1, 3, H, W] float in [0, 1], the true frames; ``moved`` needs them and is
            left out without them.

    Returns:
        name -> [N, T, H, W] bool.
    """
    if masks.ndim != 4 or masks.shape[1] < 2:
        raise ValueError(f"masks must be [N, T+1, H, W] with T >= 1, got {tuple(masks.shape)}")
    if margin < 0:
        raise ValueError(f"margin must be >= 0 pixels, got {margin}")
    if images is not None and tuple(images.shape) != (*masks.shape[:2], 3, *masks.shape[2:]):
        raise ValueError(f"images must be [N, T+1, 3, H, W] = {[*masks.shape[:2], 3, *masks.shape[2:]]}, got {tuple(images.shape)}")
    robot = masks.bool()
    start, target = robot[:, :1].expand_as(robot[:, 1:]), robot[:, 1:]
    world = ~target
    grown = grow_masks(robot, margin)
    seen = world & ~start
    away = ~grown[:, 1:] & ~grown[:, :1].expand_as(grown[:, 1:])
    sets = {"world": world, "seen": seen, "disoccluded": world & start, "near": seen & ~away, "away": away}
    if images is not None:
        sets["moved"] = moving_world_pixels(images[:, :1], images[:, 1:], start, target, margin)
    return sets


@dataclass
class WorldPixelResults:
    """PSNR per model, dataset and pixel set, and each set's share of the image.

    Attributes:
        psnr: model -> dataset -> pixel set -> mean PSNR (dB) over sequences (a sequence's PSNR is
            the mean over its steps that have pixels of the set; sequences with none are left out).
        share: dataset -> pixel set -> mean fraction of the image's pixels in the set.
        error_share: model -> dataset -> pixel set -> the set's share of the squared error summed
            over every world pixel of every scored frame (``world`` is 1).
        sequences: dataset -> number of sequences scored.
        margin: the ``near`` / ``away`` margin, pixels.
        mask_margin: pixels the recorded robot masks were grown by before forming the sets.
    """

    psnr: dict[str, dict[str, dict[str, float]]]
    share: dict[str, dict[str, float]]
    error_share: dict[str, dict[str, dict[str, float]]]
    sequences: dict[str, int]
    margin: int
    mask_margin: int = 0

    def to_dict(self) -> dict:
        return {
            "psnr": self.psnr,
            "share": self.share,
            "error_share": self.error_share,
            "sequences": self.sequences,
            "margin": self.margin,
            "mask_margin": self.mask_margin,
        }

    def to_markdown(self) -> str:
        datasets = list(self.sequences)
        head = "| model | " + " | ".join(f"{d}: {s}" for d in datasets for s in PIXEL_SETS) + " |"
        rule = "|---" * (1 + len(datasets) * len(PIXEL_SETS)) + "|"
        grown = f"; robot masks grown by {self.mask_margin} px for every row" if self.mask_margin else ""
        lines = [f"# World-pixel PSNR by pixel set (dB; `near`: within {self.margin} px of the robot{grown})", "", head, rule]
        for model, per_ds in self.psnr.items():
            lines.append(f"| {model} | " + " | ".join(_db(per_ds[d][s]) for d in datasets for s in PIXEL_SETS) + " |")
        lines.append("| share of the image | " + " | ".join(f"{100 * self.share[d][s]:.1f} %" for d in datasets for s in PIXEL_SETS) + " |")
        lines += ["", "Share of the world's squared error:", "", head, rule]
        for model, per_ds in self.error_share.items():
            lines.append(f"| {model} | " + " | ".join(f"{100 * per_ds[d][s]:.0f} %" for d in datasets for s in PIXEL_SETS) + " |")
        return "\n".join(lines) + "\n"


def _db(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.2f}"


def world_pixel_breakdown(
    models: Mapping[str, SequencePredictor],
    datasets: Mapping[str, Dataset],
    out_dir: str | Path | None = None,
    *,
    margin: int = 2,
    mask_margin: int = 0,
    batch_size: int = 64,
    max_sequences: int | None = None,
    device: str | torch.device = "cpu",
) -> WorldPixelResults:
    """Score every model on every dataset on each pixel set (one prior-mean rollout per sequence).

    Args:
        models: name -> model (add ``CopyStart()`` for the no-change floor).
        datasets: name -> dataset of training-format samples (``images``, ``masks``, ``states``, ``actions``).
        out_dir: where to write ``world_pixels.json`` and ``world_pixels.md``.
        margin: see :func:`pixel_sets`.
        mask_margin: grow the recorded robot masks by this many pixels before forming the sets, for
            every model alike, so that models with a ``mask_margin`` (which zero those pixels) and
            models without are scored on the same pixels. The models still get the recorded masks.
        batch_size: sequences per rollout batch.
        max_sequences: score at most this many sequences per dataset (the first ones).
        device: where rollouts run.
    """
    if not models or not datasets:
        raise ValueError("world_pixel_breakdown needs at least one model and one dataset")
    device = torch.device(device)
    scores: dict[str, dict[str, dict[str, float]]] = {name: {} for name in models}
    error_share: dict[str, dict[str, dict[str, float]]] = {name: {} for name in models}
    share: dict[str, dict[str, float]] = {}
    counts: dict[str, int] = {}
    for ds_name, dataset in datasets.items():
        size = len(dataset) if max_sequences is None else min(len(dataset), max_sequences)
        values: dict[str, dict[str, list[torch.Tensor]]] = {name: {s: [] for s in PIXEL_SETS} for name in models}
        squared: dict[str, dict[str, float]] = {name: dict.fromkeys(PIXEL_SETS, 0.0) for name in models}
        shares: dict[str, list[torch.Tensor]] = {s: [] for s in PIXEL_SETS}
        for batch in DataLoader(Subset(dataset, range(size)), batch_size=batch_size, shuffle=False):
            images = to_model(batch["images"]).to(device)
            masks = batch["masks"].to(device).bool()
            states = batch["states"].to(device, torch.float32)
            actions = batch["actions"].to(device, torch.float32)
            sets = pixel_sets(grow_masks(masks, mask_margin), margin, images)
            for s, keep in sets.items():
                shares[s].append(keep.float().mean((-2, -1)).mean(1))
            for name, model in models.items():
                extra = world_memory_for(model, batch, device)
                frames = model.predict_sequences(images[:, 0], actions, masks, states, sample=False, **extra).to(device).float()
                error = (frames - images[:, 1:]).square().sum(2)  # [N, T, H, W]
                for s, keep in sets.items():
                    values[name][s].append(psnr(frames, images[:, 1:], ~keep).nanmean(1))
                    squared[name][s] += float(error[keep].double().sum())
        counts[ds_name] = size
        share[ds_name] = {s: float(torch.cat(v).mean()) for s, v in shares.items()}
        for name in models:
            scores[name][ds_name] = {s: _nanmean(torch.cat(v)) for s, v in values[name].items()}
            total = squared[name]["world"]
            error_share[name][ds_name] = {s: (e / total if total > 0 else math.nan) for s, e in squared[name].items()}
    results = WorldPixelResults(psnr=scores, share=share, error_share=error_share, sequences=counts, margin=margin, mask_margin=mask_margin)
    if out_dir is not None:
        out = Path(out_dir)
        atomic_write_text(out / "world_pixels.json", json.dumps(results.to_dict(), indent=2) + "\n")
        atomic_write_text(out / "world_pixels.md", results.to_markdown())
    return results


def _nanmean(values: torch.Tensor) -> float:
    kept = values[~values.isnan()]
    return float(kept.mean()) if kept.numel() else math.nan
