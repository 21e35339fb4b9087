"""Training and fine-tuning of the learned world models (the paper's Train algorithm).

A run lives in one folder::

    out_dir/checkpoint.pt        latest checkpoint: the resume point, and the trained model at the end
    out_dir/train_config.json    the config of the run
    out_dir/tb/                  TensorBoard scalars (loss, L1, KL, teacher probability, samples/s)
                                 and image grids (truth, robot masks, predictions)

Calling :func:`train` again on the same folder resumes from ``checkpoint.pt``: the same batches,
the same noise and the same optimizer state, so an interrupted run ends bit-identical to an
uninterrupted one on the same machine (with datasets whose samples depend only on their index).
Under ``torchrun`` every process is one data-parallel replica; rank 0 logs and writes checkpoints.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import torch
from pydantic import Field
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset

from rac_core.io import atomic_write_text
from rac_core.progress import step_bar
from rac_core.resume import ResumeError, changed_settings
from rac_core.threads import tick as follow_free_cores
from rac_core.training.augment import add_occluders
from rac_core.training.data import Batch, EpochBatchSampler, SampleInfo, mix_datasets, to_batch
from rac_core.training.distributed import Replica, gather_from_replicas, join, leave, mean_over_replicas
from rac_core.training.losses import image_l1, motion_weights, world_l1
from rac_core.training.schedule import teacher_mask, teacher_probability
from rac_core.training.visuals import image_grid, mask_frames
from rac_core.validation import Device, PositiveFinite, Seed
from rac_core.world_models.checkpoints import (
    Checkpoint,
    CheckpointError,
    Fingerprint,
    capture_rng,
    library_versions,
    load_checkpoint,
    restore_rng,
    save_checkpoint,
)
from rac_core.world_models.svg import SVG, Kind, SVGOptions, SVGSpec, make_spec

__all__ = ["TrainConfig", "TrainResult", "train", "finetune", "CHECKPOINT_NAME"]

CHECKPOINT_NAME = "checkpoint.pt"
# Settings a resumed run may change without changing what it computes.
_RUN_ONLY_FIELDS = frozenset({"steps", "log_every", "image_every", "checkpoint_every", "num_workers", "device"})
# Bounds far above any real run, below sizes that would exhaust memory or overflow seeds.
MAX_STEPS = 10_000_000
MAX_BATCH_SIZE = 4096
MAX_FUTURE = 100
MAX_ACTION_DIM = 16
MAX_WORKERS = 64


def step_seed(seed: int, rank: int, step: int) -> int:
    """The seed of one step's noise on one replica: distinct per (seed, rank, step), within torch's
    generator range (below 2**64) for any seed."""
    return ((seed * 1_000_003 + rank) * 1_000_000_007 + step) % 2**64


class TrainConfig(SVGOptions):
    """How to train one world model; the backbone size fields come from :class:`SVGOptions`.

    Attributes:
        kind: ``ra``, ``vf`` or ``vf_state``.
        action_dim: A; must match the data (at most 16).
        n_future: predicted frames per subsequence; samples must hold 1 + n_future frames (at most 100).
        steps: total optimizer steps of the run (a resumed run continues up to this), at most 10 000 000.
        batch_size: samples per step and replica, at most 4096.
        lr: Adam learning rate (finite, positive).
        kl_weight: weight of KL(posterior || prior) against the L1 reconstruction (finite).
        schedule_k: scheduled-sampling constant k: ground truth is fed with probability
            k / (k + exp(step / k)); smaller k reaches multi-step training sooner (finite, positive).
        seed: seeds initialisation, batch order and noise (0 to 2**32 - 1).
        device: ``cpu`` or ``cuda`` (any torch device string).
        num_workers: DataLoader worker processes, at most 64.
        dataset_weights: optional share of each dataset in the drawn batches (finite, positive).
        init_from: checkpoint to start from (fine-tuning); its network shape is used.
        occluder_probability: share of training sequences whose robot masks get random static
            rectangles added (robot-aware kinds only; :mod:`rac_core.training.augment`), for
            robustness to target robots larger than the source robot. 0 trains as in the paper.
        motion_weight: extra loss weight of the target pixels where the world moved since the
            previous true frame, away from the robot (:func:`rac_core.training.losses.motion_weights`;
            every kind alike). 0 trains as in the paper.
        log_every, image_every, checkpoint_every: intervals in steps.
    """

    kind: Kind = "ra"
    action_dim: int = Field(2, ge=1, le=MAX_ACTION_DIM)
    n_future: int = Field(5, ge=1, le=MAX_FUTURE)
    steps: int = Field(150_000, ge=1, le=MAX_STEPS)
    batch_size: int = Field(16, ge=1, le=MAX_BATCH_SIZE)
    lr: PositiveFinite = 3e-4
    kl_weight: float = Field(1e-4, ge=0, allow_inf_nan=False)
    schedule_k: PositiveFinite = 4000.0
    seed: Seed = 0
    device: Device = "cpu"
    num_workers: int = Field(0, ge=0, le=MAX_WORKERS)
    dataset_weights: tuple[PositiveFinite, ...] | None = None
    init_from: Path | None = None
    occluder_probability: float = Field(0.0, ge=0.0, le=1.0)
    motion_weight: float = Field(0.0, ge=0.0, le=1000.0, allow_inf_nan=False)
    log_every: int = Field(50, ge=1)
    image_every: int = Field(1000, ge=1)
    checkpoint_every: int = Field(1000, ge=1)


@dataclass
class TrainResult:
    """What a finished run hands back.

    Attributes:
        network: the trained network (unwrapped, in train mode, on the training device).
        kind: its kind.
        step: optimizer steps taken in total (including those before a resume).
        checkpoint: path of the final checkpoint.
        loss: mean loss over the last logging window (nan if this call took no step).
        history: one dict per logging window of this call: step, loss, l1, kl, teacher, samples_per_s.
        samples_per_s: mean training throughput of this call over all replicas.
    """

    network: SVG
    kind: str
    step: int
    checkpoint: Path
    loss: float
    history: list[dict[str, float]] = field(default_factory=list)
    samples_per_s: float = float("nan")


def train(
    config: TrainConfig,
    datasets: Sequence[Dataset],
    out_dir: str | Path,
    *,
    fingerprint: Fingerprint = None,
    progress: bool = True,
) -> TrainResult:
    """Train (or resume training) a world model on one or more datasets.

    Args:
        config: the run's settings.
        datasets: one or more datasets of samples as described in :mod:`rac_core.training.data`
            (several robots are mixed into one run, weighted by ``config.dataset_weights``).
        out_dir: the run folder; an existing ``checkpoint.pt`` there is resumed.
        fingerprint: identifies the training data (str or JSON-able dict); stored in checkpoints
            and checked on resume.
        progress: show a progress bar with loss and samples/s (rank 0 only).

    Raises:
        ValueError: the data does not match the config, or the folder holds a run with other settings.
        CheckpointError: a checkpoint cannot be read.
    """
    replica = join(config.device)
    try:
        return _Run(config, datasets, Path(out_dir), fingerprint, replica).train(progress)
    finally:
        leave(replica)


def finetune(
    checkpoint: str | Path,
    datasets: Sequence[Dataset],
    out_dir: str | Path,
    *,
    steps: int = 10_000,
    lr: float = 1e-4,
    batch_size: int = 10,
    fingerprint: Fingerprint = None,
    progress: bool = True,
    **overrides: Any,
) -> TrainResult:
    """Few-shot transfer: continue training a checkpoint's weights on new data with a fresh optimizer.

    The run keeps the checkpoint's kind, network shape and training settings except the ones
    given here (defaults from the paper: 10 000 steps at 1e-4, batch 10), ``dataset_weights``
    (reset) and ``overrides`` (any :class:`TrainConfig` field). Resuming an interrupted
    fine-tuning run works as for :func:`train`.
    """
    source = load_checkpoint(checkpoint)
    settings = {k: v for k, v in source.config.items() if k in TrainConfig.model_fields}
    # The pre-training mix of datasets says nothing about the fine-tuning data.
    settings.update(steps=steps, lr=lr, batch_size=batch_size, init_from=Path(checkpoint), dataset_weights=None)
    settings.update(overrides)
    return train(TrainConfig.model_validate(settings), datasets, out_dir, fingerprint=fingerprint, progress=progress)


class _Run:
    """One call of :func:`train`: set-up, the step loop, logging and checkpoints."""

    def __init__(self, config: TrainConfig, datasets: Sequence[Dataset], out_dir: Path, fingerprint: Fingerprint, replica: Replica) -> None:
        self.config, self.out_dir, self.fingerprint, self.replica = config, out_dir, fingerprint, replica
        self.dataset, self.weights, info = mix_datasets(datasets, config.dataset_weights)
        if info.action_dim != config.action_dim:
            raise ValueError(f"the data has {info.action_dim}-D actions but the config says action_dim={config.action_dim}")
        if info.steps != config.n_future:
            raise ValueError(
                f"the data's subsequences have {info.steps + 1} frames but the config expects 1 + n_future = {1 + config.n_future}"
            )
        self.checkpoint_path = out_dir / CHECKPOINT_NAME
        resume = load_checkpoint(self.checkpoint_path) if self.checkpoint_path.exists() else None
        start = load_checkpoint(config.init_from) if resume is None and config.init_from is not None else None
        spec = self._spec(info, resume or start)

        torch.manual_seed(config.seed)  # identical initial weights on every replica
        self.network = SVG(spec).to(replica.device)
        self.optimizer = torch.optim.Adam(self.network.parameters(), lr=config.lr)
        self.step = 0
        if resume is not None:
            self._check_resumable(resume)
            self.network.load_state_dict(resume.model)
            self.optimizer.load_state_dict(resume.optimizer)
            self.step = resume.step
            if resume.rng is not None and len(resume.rng) == replica.world_size:
                restore_rng(resume.rng[replica.rank])
        elif start is not None:
            self.network.load_state_dict(start.model)
        self.model: torch.nn.Module = self.network
        if replica.world_size > 1:
            ids = [replica.device.index] if replica.device.type == "cuda" else None
            self.model = DistributedDataParallel(self.network, device_ids=ids)

    def _spec(self, info: SampleInfo, source: Checkpoint | None) -> SVGSpec:
        config = self.config
        if source is None:
            return make_spec(config.kind, config, info.image_size, info.action_dim)
        spec = source.spec
        if source.kind != config.kind:
            raise ValueError(f"checkpoint {source.path} holds a {source.kind!r} model but the config trains kind {config.kind!r}")
        if spec.image_size != info.image_size or spec.action_dim != info.action_dim:
            raise ValueError(
                f"checkpoint {source.path} was trained on {spec.image_size[0]}x{spec.image_size[1]} images with "
                f"{spec.action_dim}-D actions, but the data has {info.image_size[0]}x{info.image_size[1]} images "
                f"with {info.action_dim}-D actions"
            )
        return spec

    def _check_resumable(self, resume: Checkpoint) -> None:
        changed = changed_settings(resume.config, self.config.model_dump(mode="json"), free=_RUN_ONLY_FIELDS)
        if changed:
            raise ResumeError(f"{self.checkpoint_path} belongs to a run with other settings ({'; '.join(changed)}); use another folder")
        if resume.fingerprint != self.fingerprint:
            raise ValueError(
                f"{self.checkpoint_path} was trained on data with fingerprint {resume.fingerprint!r}, "
                f"not {self.fingerprint!r}; use another folder"
            )
        if resume.optimizer is None:
            raise CheckpointError(f"{self.checkpoint_path} holds no optimizer state and cannot be resumed")

    # -- the loop ---------------------------------------------------------------------------------

    def train(self, progress: bool) -> TrainResult:
        config, replica = self.config, self.replica
        main = replica.is_main
        if main:
            atomic_write_text(self.out_dir / "train_config.json", json.dumps(config.model_dump(mode="json"), indent=2) + "\n")
        sampler = EpochBatchSampler(
            len(self.dataset),
            config.batch_size,
            seed=config.seed,
            rank=replica.rank,
            world_size=replica.world_size,
            start_step=self.step,
            weights=self.weights,
        )
        loader = DataLoader(
            self.dataset,
            batch_sampler=sampler,
            num_workers=config.num_workers,
            pin_memory=replica.device.type == "cuda",
            generator=torch.Generator().manual_seed(config.seed + replica.rank),
        )
        writer = None
        if main:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(log_dir=str(self.out_dir / "tb"), purge_step=self.step or None)
        bar = step_bar(config.steps, progress and main, initial=self.step)
        history: list[dict[str, float]] = []
        window = torch.zeros(3, dtype=torch.float64)  # loss, l1, kl sums over the window
        window_steps, window_start = 0, time.perf_counter()
        run_start, run_steps = window_start, 0
        self.network.train()
        try:
            batches = iter(loader)
            while self.step < config.steps:
                batch = to_batch(next(batches), replica.device)
                losses, prediction, teacher = self._step(batch)
                follow_free_cores()  # other work on the machine may have started or stopped
                self.step += 1
                run_steps += 1
                window += torch.tensor(losses, dtype=torch.float64)
                window_steps += 1
                last = self.step == config.steps
                if self.step % config.log_every == 0 or last:
                    means = mean_over_replicas(window / window_steps, replica).tolist()
                    elapsed = time.perf_counter() - window_start
                    rate = window_steps * config.batch_size * replica.world_size / max(elapsed, 1e-9)
                    entry = dict(step=self.step, loss=means[0], l1=means[1], kl=means[2], teacher=teacher, samples_per_s=rate)
                    history.append(entry)
                    if writer is not None:
                        for name in ("loss", "l1", "kl", "teacher", "samples_per_s"):
                            writer.add_scalar(f"train/{name}", entry[name], self.step)
                    bar.set_postfix(loss=f"{means[0]:.4f}", samples_s=f"{rate:.1f}", refresh=False)
                    window.zero_()
                    window_steps, window_start = 0, time.perf_counter()
                if writer is not None and (self.step % config.image_every == 0 or self.step == 1):
                    writer.add_image("train/rollouts", self._grid(batch, prediction), self.step)
                if self.step % config.checkpoint_every == 0 or last:
                    self._save()
                bar.update(1)
        finally:
            bar.close()
            if writer is not None:
                writer.close()
        seconds = time.perf_counter() - run_start
        return TrainResult(
            network=self.network,
            kind=self.config.kind,
            step=self.step,
            checkpoint=self.checkpoint_path,
            loss=history[-1]["loss"] if history else float("nan"),
            history=history,
            samples_per_s=run_steps * config.batch_size * replica.world_size / seconds if run_steps else float("nan"),
        )

    def _step(self, batch: Batch) -> tuple[list[float], torch.Tensor, float]:
        """One optimizer step; returns (loss, l1, kl), the predictions and the teacher probability."""
        config, replica = self.config, self.replica
        # Noise depends only on (seed, rank, step): resumed runs and replicas draw what they should.
        generator = torch.Generator(replica.device).manual_seed(step_seed(config.seed, replica.rank, self.step))
        n, steps = batch.actions.shape[:2]
        probability = teacher_probability(self.step, config.schedule_k)
        teacher = teacher_mask(n, steps, probability, generator, replica.device)
        spec = self.network.spec
        masks = add_occluders(batch.masks, config.occluder_probability, generator) if spec.robot_aware else batch.masks
        out = self.model(
            batch.images,
            batch.actions,
            masks if spec.robot_aware else None,
            batch.states if spec.state_dim else None,
            teacher,
            generator,
        )
        target = batch.images[:, 1:]
        robot = self.network.robot_masks(masks)
        weights = motion_weights(batch.images, robot, config.motion_weight) if config.motion_weight else None
        if spec.robot_aware:
            l1 = world_l1(out.predictions, target, robot[:, 1:], weights).mean()
        else:
            l1 = image_l1(out.predictions, target, weights).mean()
        kl = out.kl.mean()
        loss = l1 + config.kl_weight * kl
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return [loss.item(), l1.item(), kl.item()], out.predictions.detach(), probability

    def _grid(self, batch: Batch, prediction: torch.Tensor, samples: int = 4) -> torch.Tensor:
        rows = []
        for i in range(min(samples, prediction.shape[0])):
            rows += [batch.images[i], mask_frames(batch.masks[i]), prediction[i]]
        return image_grid(rows)

    def _save(self) -> None:
        rng = gather_from_replicas(capture_rng(), self.replica)
        if not self.replica.is_main:
            return
        save_checkpoint(
            self.checkpoint_path,
            Checkpoint(
                kind=self.config.kind,
                spec=self.network.spec,
                model=self.network.state_dict(),
                step=self.step,
                config=self.config.model_dump(mode="json"),
                versions=library_versions(),
                fingerprint=self.fingerprint,
                optimizer=self.optimizer.state_dict(),
                rng=rng,
            ),
        )
