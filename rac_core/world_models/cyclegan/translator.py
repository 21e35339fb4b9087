"""CycleGAN checkpoints and the trained translator A -> B they hold.

A checkpoint is a dict of tensors and plain containers, written atomically and read with
``torch.load(weights_only=True)``, like the world-model checkpoints. Fields:

==================  ========================================================================
``format``          :data:`TRANSLATOR_FORMAT`
``spec``            :class:`~rac_core.world_models.cyclegan.networks.CycleGANSpec` as a dict
``generator_ab``    state_dict of G: A -> B (test-time robot to train-time robot look)
``generator_ba``    state_dict of F: B -> A
``discriminators``  ``{"a": state_dict, "b": state_dict}`` (None in exported weights)
``robots``          ``{"a": name, "b": name}``: the robot each domain's images show
``step``            optimizer steps taken
``config``          the training config (JSON-able dict)
``versions``        ``torch`` and ``rac-core`` versions that wrote it
``fingerprint``     the training data's fingerprint
``optimizers``      ``{"generators": ..., "discriminators": ...}`` Adam states (None in exported weights)
``pools``           ``{"a": [N, 3, H, W], "b": [N, 3, H, W]}`` image history pools (None in exported weights)
==================  ========================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from rac_core.io import atomic_path, read_weights_file
from rac_core.world_models.checkpoints import CheckpointError
from rac_core.world_models.cyclegan.networks import CycleGANSpec, ResnetGenerator

__all__ = ["TRANSLATOR_FORMAT", "Translator", "TranslatorCheckpoint", "load_translator", "save_translator"]

TRANSLATOR_FORMAT = "rac-cyclegan/1"
_REQUIRED = ("format", "spec", "generator_ab", "generator_ba", "discriminators", "robots", "step", "config", "versions",
             "fingerprint", "optimizers", "pools")


@dataclass
class TranslatorCheckpoint:
    """The contents of one CycleGAN checkpoint (see the module docstring)."""

    spec: CycleGANSpec
    generator_ab: dict[str, torch.Tensor]
    generator_ba: dict[str, torch.Tensor]
    robots: dict[str, str]
    step: int = 0
    config: dict[str, Any] | None = None
    versions: dict[str, str] | None = None
    fingerprint: Any = None
    discriminators: dict[str, dict[str, torch.Tensor]] | None = None
    optimizers: dict[str, Any] | None = None
    pools: dict[str, torch.Tensor] | None = None
    path: Path | None = None


def _cpu(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu() for k, v in state.items()}


def save_translator(path: str | Path, checkpoint: TranslatorCheckpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (temp file + ``os.replace``); returns ``path``."""
    path = Path(path)
    discriminators = None if checkpoint.discriminators is None else {k: _cpu(v) for k, v in checkpoint.discriminators.items()}
    pools = None if checkpoint.pools is None else {k: v.detach().cpu() for k, v in checkpoint.pools.items()}
    payload = {
        "format": TRANSLATOR_FORMAT,
        "spec": checkpoint.spec.to_dict(),
        "generator_ab": _cpu(checkpoint.generator_ab),
        "generator_ba": _cpu(checkpoint.generator_ba),
        "discriminators": discriminators,
        "robots": dict(checkpoint.robots),
        "step": int(checkpoint.step),
        "config": checkpoint.config or {},
        "versions": checkpoint.versions or {},
        "fingerprint": checkpoint.fingerprint,
        "optimizers": checkpoint.optimizers,
        "pools": pools,
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_translator(path: str | Path, map_location: str | torch.device = "cpu") -> TranslatorCheckpoint:
    """Read a checkpoint written by :func:`save_translator`.

    Raises:
        CheckpointError: the file is missing, corrupt, unsafe (pickled objects), not a CycleGAN
            checkpoint (a world-model checkpoint, say) or lacks a field; the message names the file.
    """
    path = Path(path)
    data = read_weights_file(path, CheckpointError, what="translator checkpoint", kind="CycleGAN translator checkpoint", format=TRANSLATOR_FORMAT,
                             required=_REQUIRED, map_location=map_location)
    try:
        spec = CycleGANSpec.from_dict(data["spec"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"translator checkpoint {path} has an invalid spec: {exc}") from None
    return TranslatorCheckpoint(
        spec=spec,
        generator_ab=data["generator_ab"],
        generator_ba=data["generator_ba"],
        robots=data["robots"],
        step=int(data["step"]),
        config=data["config"],
        versions=data["versions"],
        fingerprint=data["fingerprint"],
        discriminators=data["discriminators"],
        optimizers=data["optimizers"],
        pools=data["pools"],
        path=path,
    )


class Translator:
    """The two generators of a CycleGAN in eval mode: A -> B (the one planning uses) and back.

    Attributes:
        spec: the networks' shape; ``spec.image_size`` is (W, H).
        robots: ``{"a": ..., "b": ...}``, the robot each domain shows.
        forward_net: G: A -> B.
        backward_net: F: B -> A (for cycle reconstructions in figures).
    """

    def __init__(self, spec: CycleGANSpec, forward_net: ResnetGenerator, backward_net: ResnetGenerator, robots: dict[str, str]) -> None:
        self.spec = spec
        self.robots = dict(robots)
        self.forward_net = forward_net.eval()
        self.backward_net = backward_net.eval()
        self.device = next(forward_net.parameters()).device

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device = "cpu") -> Translator:
        checkpoint = load_translator(path)
        nets = []
        for name in ("generator_ab", "generator_ba"):
            net = ResnetGenerator(checkpoint.spec)
            try:
                net.load_state_dict(getattr(checkpoint, name))
            except RuntimeError as exc:
                raise CheckpointError(f"translator checkpoint {path}: {name} does not fit its spec ({str(exc).splitlines()[0]})") from None
            nets.append(net.to(device))
        return cls(checkpoint.spec, nets[0], nets[1], checkpoint.robots)

    @property
    def image_size(self) -> tuple[int, int]:
        return self.spec.image_size

    def translate(self, images: torch.Tensor) -> torch.Tensor:
        """A -> B: ``[N, 3, H, W]`` float in [0, 1] -> ``[N, 3, H, W]`` float in [0, 1] (on the input's device)."""
        return self._run(self.forward_net, images)

    def reconstruct(self, images: torch.Tensor) -> torch.Tensor:
        """B -> A, the way back of the cycle: same shapes and range as :meth:`translate`."""
        return self._run(self.backward_net, images)

    def _run(self, net: ResnetGenerator, images: torch.Tensor) -> torch.Tensor:
        width, height = self.spec.image_size
        if images.ndim != 4 or tuple(images.shape[1:]) != (3, height, width):
            raise ValueError(f"the translator takes images [N, 3, {height}, {width}], got {tuple(images.shape)}")
        with torch.inference_mode():
            out = net(images.to(self.device, torch.float32) * 2 - 1)
        return ((out + 1) / 2).clamp(0, 1).to(images.device)
