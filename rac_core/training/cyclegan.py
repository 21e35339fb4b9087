"""Training the CycleGAN translator of the ``cyclegan`` baseline (Zhu et al. 2017; used as in AVID).

Domain A is the robot whose images get translated (the test-time robot, e.g. the Franka), domain B
the look they are translated into (the train-time robot, e.g. the SO-101). Frames of the main view
(view 0) are drawn unpaired from each folder. Losses per step, with G: A -> B, F: B -> A::

    generators:      LSGAN(D_B(G(a)), 1) + LSGAN(D_A(F(b)), 1)
                     + lambda (|F(G(a)) - a|_1 + |G(F(b)) - b|_1)                  cycle, lambda = 10
                     + identity * lambda (|G(b) - b|_1 + |F(a) - a|_1)             identity, 0.5 lambda
    discriminators:  0.5 (LSGAN(D(real), 1) + LSGAN(D(pooled fake), 0)), each domain

with an image history pool of 50 fakes per domain and Adam (2e-4, betas 0.5, 0.999) whose rate
decays linearly to 0 over the second half of the steps.

A run lives in one folder::

    out_dir/checkpoint.pt       latest checkpoint: the resume point, and the translator at the end
    out_dir/train_config.json   the config of the run
    out_dir/translation.png     held-out target frames: input | translated | reconstruction rows
    out_dir/quality.json        the translation-quality figures on held-out frames

Rerunning on the same folder resumes from ``checkpoint.pt``. Each step's frames and pool draws
come from a generator seeded by (seed, step), so a resumed run draws what an uninterrupted one would.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field

from rac_core.data import fingerprint
from rac_core.images import to_uint8
from rac_core.io import atomic_write_bytes, atomic_write_text, encode_png
from rac_core.progress import step_bar
from rac_core.resume import ResumeError, changed_settings
from rac_core.threads import tick as follow_free_cores
from rac_core.training.cyclegan_data import (
    DomainError,
    Frames,
    ImagePool,
    describe_robots,
    domain_robot,
    held_out,
    spread,
)
from rac_core.training.visuals import image_grid
from rac_core.validation import Device, PositiveFinite, Seed
from rac_core.world_models.checkpoints import CheckpointError, library_versions
from rac_core.world_models.cyclegan.networks import (
    CycleGANSpec,
    PatchDiscriminator,
    ResnetGenerator,
)
from rac_core.world_models.cyclegan.quality import (
    TranslationQuality,
    translation_quality,
)
from rac_core.world_models.cyclegan.translator import (
    Translator,
    TranslatorCheckpoint,
    load_translator,
    save_translator,
)

__all__ = [
    "CHECKPOINT_NAME",
    "CycleGANResult",
    "CycleGANTrainConfig",
    "DomainError",
    "ImagePool",
    "describe_robots",
    "domain_robot",
    "train_cyclegan",
    "write_translation_grid",
]

CHECKPOINT_NAME = "checkpoint.pt"
# Settings a resumed run may change without changing what a step computes.
_RUN_ONLY_FIELDS = frozenset({"steps", "checkpoint_every", "device", "quality_frames", "grid_frames"})


class CycleGANTrainConfig(BaseModel):
    """How to train one translator.

    Attributes:
        ngf, ndf, blocks, disc_layers: network sizes (see :class:`CycleGANSpec`; the defaults train
            at 64 x 48 on a CPU).
        steps: total optimizer steps (a resumed run continues up to this; the learning rate decays
            over the second half of this many).
        batch_size: frames per domain and step (1 in the paper).
        lr, beta1, beta2: Adam.
        cycle_weight: lambda of the cycle-consistency L1.
        identity_weight: the identity loss's weight as a share of lambda (0.5: 0.5 lambda).
        pool_size: fakes kept per domain for the discriminators (0: no pool).
        val_fraction: share of episodes held out for the quality figures and the grid.
        quality_frames: held-out frames (at most) the quality figures are computed on.
        grid_frames: held-out frames shown in ``translation.png``.
        checkpoint_every: steps between checkpoints.
        seed, device: as for world-model training.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    ngf: int = Field(16, ge=1, le=256)
    ndf: int = Field(16, ge=1, le=256)
    blocks: int = Field(3, ge=1, le=32)
    disc_layers: int = Field(3, ge=2, le=6)
    steps: int = Field(5000, ge=1, le=10_000_000)
    batch_size: int = Field(1, ge=1, le=1024)
    lr: PositiveFinite = 2e-4
    beta1: float = Field(0.5, ge=0.0, lt=1.0)
    beta2: float = Field(0.999, ge=0.0, lt=1.0)
    cycle_weight: float = Field(10.0, ge=0.0, allow_inf_nan=False)
    identity_weight: float = Field(0.5, ge=0.0, allow_inf_nan=False)
    pool_size: int = Field(50, ge=0, le=10_000)
    val_fraction: float = Field(0.1, ge=0.0, lt=1.0)
    quality_frames: int = Field(64, ge=1, le=100_000)
    grid_frames: int = Field(4, ge=1, le=64)
    checkpoint_every: int = Field(500, ge=1)
    seed: Seed = 0
    device: Device = "cpu"

    def spec(self, image_size: tuple[int, int]) -> CycleGANSpec:
        return CycleGANSpec(image_size=image_size, ngf=self.ngf, ndf=self.ndf, blocks=self.blocks, disc_layers=self.disc_layers)


@dataclass
class CycleGANResult:
    """What a finished run hands back.

    Attributes:
        translator: the trained generators (eval mode, on the training device).
        robots: ``{"a": ..., "b": ...}``.
        step: optimizer steps taken in total.
        checkpoint: path of the final checkpoint.
        losses: mean generator and discriminator losses over this call's steps (nan if it took none).
        seconds_per_step: wall time per step of this call.
        quality: figures on held-out frames (None when no episode was held out).
        grid: path of ``translation.png`` (None when no episode was held out).
    """

    translator: Translator
    robots: dict[str, str]
    step: int
    checkpoint: Path
    losses: dict[str, float] = field(default_factory=dict)
    seconds_per_step: float = float("nan")
    quality: TranslationQuality | None = None
    grid: Path | None = None


def _step_seed(seed: int, step: int) -> int:
    return (seed * 1_000_000_007 + step) % 2**63


def _lsgan(scores: torch.Tensor, real: bool) -> torch.Tensor:
    return F.mse_loss(scores, torch.full_like(scores, 1.0 if real else 0.0))


def _learning_rate(config: CycleGANTrainConfig, step: int) -> float:
    """Constant over the first half of the steps, then linear down to 0 at the last step."""
    half = config.steps // 2
    if step < half:
        return config.lr
    return config.lr * max(0.0, 1.0 - (step - half) / max(1, config.steps - half))


class _Run:
    """One call of :func:`train_cyclegan`."""

    def __init__(self, config: CycleGANTrainConfig, target: Path, source: Path, out_dir: Path) -> None:
        self.config, self.out_dir = config, out_dir
        self.robots = {"a": domain_robot(target, "A"), "b": domain_robot(source, "B")}
        self.frames = {"a": Frames(target, "train", config.val_fraction, config.seed), "b": Frames(source, "train", config.val_fraction, config.seed)}
        self.held_out = {"a": held_out(target, config.val_fraction, config.seed), "b": held_out(source, config.val_fraction, config.seed)}
        sizes = {d: self.frames[d].dataset.image_size for d in ("a", "b")}
        if sizes["a"] != sizes["b"]:
            raise ValueError(
                f"the two domains have different image sizes: {target} {sizes['a'][0]}x{sizes['a'][1]}, "
                f"{source} {sizes['b'][0]}x{sizes['b'][1]}"
            )
        self.spec = config.spec(sizes["a"])
        self.fingerprint = {"a": fingerprint(target), "b": fingerprint(source)}
        self.device = torch.device(config.device)
        torch.manual_seed(config.seed)
        self.g_ab, self.g_ba = ResnetGenerator(self.spec).to(self.device), ResnetGenerator(self.spec).to(self.device)
        self.d_a, self.d_b = PatchDiscriminator(self.spec).to(self.device), PatchDiscriminator(self.spec).to(self.device)
        betas = (config.beta1, config.beta2)
        self.opt_g = torch.optim.Adam([*self.g_ab.parameters(), *self.g_ba.parameters()], lr=config.lr, betas=betas)
        self.opt_d = torch.optim.Adam([*self.d_a.parameters(), *self.d_b.parameters()], lr=config.lr, betas=betas)
        self.pools = {"a": ImagePool(config.pool_size), "b": ImagePool(config.pool_size)}
        self.step = 0
        self.checkpoint_path = out_dir / CHECKPOINT_NAME
        if self.checkpoint_path.exists():
            self._resume(load_translator(self.checkpoint_path, self.device))

    def _resume(self, saved: TranslatorCheckpoint) -> None:
        path = self.checkpoint_path
        changed = changed_settings(saved.config or {}, self.config.model_dump(mode="json"), free=_RUN_ONLY_FIELDS)
        if changed:
            raise ResumeError(f"{path} belongs to a run with other settings ({'; '.join(changed)}); use another folder")
        if saved.fingerprint != self.fingerprint or saved.robots != self.robots:
            raise ValueError(
                f"{path} was trained on other data (robots {saved.robots}, fingerprint {saved.fingerprint}), "
                f"not robots {self.robots}, fingerprint {self.fingerprint}; use another folder"
            )
        if saved.discriminators is None or saved.optimizers is None or saved.pools is None:
            raise CheckpointError(f"{path} holds exported weights without training state and cannot be resumed")
        self.g_ab.load_state_dict(saved.generator_ab)
        self.g_ba.load_state_dict(saved.generator_ba)
        self.d_a.load_state_dict(saved.discriminators["a"])
        self.d_b.load_state_dict(saved.discriminators["b"])
        self.opt_g.load_state_dict(saved.optimizers["generators"])
        self.opt_d.load_state_dict(saved.optimizers["discriminators"])
        self.pools = {d: ImagePool(self.config.pool_size, saved.pools[d].to(self.device)) for d in ("a", "b")}
        self.step = saved.step

    def train(self, progress: bool) -> CycleGANResult:
        config = self.config
        self.out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out_dir / "train_config.json", json.dumps(config.model_dump(mode="json"), indent=2) + "\n")
        sums = torch.zeros(2, dtype=torch.float64)
        steps_run, start = 0, time.perf_counter()
        bar = step_bar(config.steps, progress, desc="cyclegan", initial=self.step)
        try:
            while self.step < config.steps:
                losses = self._step()
                follow_free_cores()  # other work on the machine may have started or stopped
                self.step += 1
                steps_run += 1
                sums += torch.tensor(losses, dtype=torch.float64)
                bar.set_postfix(loss_g=f"{losses[0]:.3f}", loss_d=f"{losses[1]:.3f}", refresh=False)
                if self.step % config.checkpoint_every == 0 or self.step == config.steps:
                    self._save()
                bar.update(1)
        finally:
            bar.close()
        seconds = time.perf_counter() - start
        translator = Translator(self.spec, self.g_ab, self.g_ba, self.robots)
        result = CycleGANResult(
            translator=translator,
            robots=self.robots,
            step=self.step,
            checkpoint=self.checkpoint_path,
            losses={"generators": float(sums[0] / steps_run), "discriminators": float(sums[1] / steps_run)} if steps_run else
            {"generators": float("nan"), "discriminators": float("nan")},
            seconds_per_step=seconds / steps_run if steps_run else float("nan"),
        )
        self._figures(result)
        return result

    def _step(self) -> list[float]:
        """One generator and one discriminator update; returns (generator loss, discriminator loss)."""
        config, device = self.config, self.device
        generator = torch.Generator().manual_seed(_step_seed(config.seed, self.step))
        picks = {d: torch.randint(len(self.frames[d]), (config.batch_size,), generator=generator).tolist() for d in ("a", "b")}
        a = self.frames["a"].take(picks["a"])[0].to(device) * 2 - 1  # [B, 3, H, W] in [-1, 1]
        b = self.frames["b"].take(picks["b"])[0].to(device) * 2 - 1
        lr = _learning_rate(config, self.step)
        for optimizer in (self.opt_g, self.opt_d):
            for group in optimizer.param_groups:
                group["lr"] = lr

        # Generators, against discriminators held fixed.
        for net in (self.d_a, self.d_b):
            net.requires_grad_(False)
        fake_b, fake_a = self.g_ab(a), self.g_ba(b)
        adversarial = _lsgan(self.d_b(fake_b), True) + _lsgan(self.d_a(fake_a), True)
        cycle = F.l1_loss(self.g_ba(fake_b), a) + F.l1_loss(self.g_ab(fake_a), b)
        loss_g = adversarial + config.cycle_weight * cycle
        if config.identity_weight > 0:
            identity = F.l1_loss(self.g_ab(b), b) + F.l1_loss(self.g_ba(a), a)
            loss_g = loss_g + config.identity_weight * config.cycle_weight * identity
        self.opt_g.zero_grad(set_to_none=True)
        loss_g.backward()
        self.opt_g.step()

        # Discriminators, on real images and on fakes from the history pools.
        for net in (self.d_a, self.d_b):
            net.requires_grad_(True)
        pooled_b = self.pools["b"].query(fake_b, generator)
        pooled_a = self.pools["a"].query(fake_a, generator)
        loss_d = 0.5 * (_lsgan(self.d_b(b), True) + _lsgan(self.d_b(pooled_b), False)) + 0.5 * (
            _lsgan(self.d_a(a), True) + _lsgan(self.d_a(pooled_a), False)
        )
        self.opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        self.opt_d.step()
        return [loss_g.item(), loss_d.item()]

    def _save(self) -> None:
        width, height = self.spec.image_size
        like = torch.zeros(1, 3, height, width)
        save_translator(
            self.checkpoint_path,
            TranslatorCheckpoint(
                spec=self.spec,
                generator_ab=self.g_ab.state_dict(),
                generator_ba=self.g_ba.state_dict(),
                robots=self.robots,
                step=self.step,
                config=self.config.model_dump(mode="json"),
                versions=library_versions(),
                fingerprint=self.fingerprint,
                discriminators={"a": self.d_a.state_dict(), "b": self.d_b.state_dict()},
                optimizers={"generators": self.opt_g.state_dict(), "discriminators": self.opt_d.state_dict()},
                pools={d: self.pools[d].state(like) for d in ("a", "b")},
            ),
        )

    def _figures(self, result: CycleGANResult) -> None:
        """The grid and the quality figures on held-out frames (skipped when a domain has none)."""
        held_a, held_b = self.held_out["a"], self.held_out["b"]
        if held_a is None or held_b is None:
            return
        count = self.config.quality_frames
        target, target_masks = held_a.take(spread(len(held_a), count))
        source, source_masks = held_b.take(spread(len(held_b), count))
        result.grid = write_translation_grid(self.out_dir / "translation.png", result.translator, target[: self.config.grid_frames])
        result.quality = translation_quality(result.translator.translate, target, target_masks, source, source_masks)
        record = {"robots": self.robots, "step": self.step, **result.quality.to_dict()}
        atomic_write_text(self.out_dir / "quality.json", json.dumps(record, indent=2) + "\n")


def write_translation_grid(path: str | Path, translator: Translator, frames: torch.Tensor) -> Path:
    """Write a PNG of ``frames [N, 3, H, W]`` (in [0, 1], domain A) in three rows: input, translated
    A -> B, reconstructed B -> A; one column per frame. Written atomically; returns ``path``."""
    translated = translator.translate(frames)
    grid = image_grid([frames, translated, translator.reconstruct(translated)])  # [3, H', W']
    atomic_write_bytes(path, encode_png(to_uint8(grid).numpy()))
    return Path(path)


def train_cyclegan(
    config: CycleGANTrainConfig, target: str | Path, source: str | Path, out_dir: str | Path, *, progress: bool = True
) -> CycleGANResult:
    """Train (or resume) a translator from ``target`` robot images (domain A) to ``source`` robot looks (domain B).

    Args:
        config: the run's settings.
        target: folder of shards of the test-time robot, whose images get translated.
        source: folder of shards of the train-time robot, whose look they take.
        out_dir: the run folder; an existing ``checkpoint.pt`` there is resumed.
        progress: show a progress bar.

    Raises:
        DomainError: a folder has no shards or several robots.
        ValueError: the domains' image sizes differ, or the folder holds a run with other settings or data.
        CheckpointError: the folder's checkpoint cannot be read.
    """
    return _Run(config, Path(target), Path(source), Path(out_dir)).train(progress)
