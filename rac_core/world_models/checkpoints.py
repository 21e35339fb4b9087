"""World-model checkpoints: written atomically, read with ``torch.load(weights_only=True)``.

A checkpoint is a dict of tensors and plain containers (no pickled classes), so loading one never
runs code from the file. Fields:

=================  ==========================================================================
``format``         :data:`CHECKPOINT_FORMAT`
``kind``           ``ra``, ``vf`` or ``vf_state``
``spec``           :class:`~rac_core.world_models.svg.SVGSpec` as a dict (the network's shape)
``model``          network ``state_dict``
``step``           optimizer steps taken
``config``         the training config (JSON-able dict)
``versions``       ``torch`` and ``rac-core`` versions that wrote it
``fingerprint``    the training data's fingerprint, as passed by the caller (str, dict or None)
``optimizer``      optimizer ``state_dict`` (None in exported weights)
``rng``            one dict of RNG states per data-parallel replica (None in exported weights)
=================  ==========================================================================
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rac_core.io import atomic_path, read_weights_file
from rac_core.world_models.svg import KINDS, SVGSpec

__all__ = [
    "CHECKPOINT_FORMAT",
    "Checkpoint",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "library_versions",
    "capture_rng",
    "restore_rng",
]

CHECKPOINT_FORMAT = "rac-world-model/1"
_REQUIRED = ("format", "kind", "spec", "model", "step", "config", "versions", "fingerprint", "optimizer", "rng")

Fingerprint = str | dict[str, Any] | None


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, unsafe or not a rac world-model checkpoint; the message names the file."""


@dataclass
class Checkpoint:
    """The contents of one checkpoint file (see the module docstring for the fields)."""

    kind: str
    spec: SVGSpec
    model: dict[str, torch.Tensor]
    step: int
    config: dict[str, Any]
    versions: dict[str, str]
    fingerprint: Fingerprint = None
    optimizer: dict[str, Any] | None = None
    rng: list[dict[str, Any]] | None = None
    path: Path | None = None


def library_versions() -> dict[str, str]:
    """Versions of the libraries whose behaviour a checkpoint depends on."""
    try:
        rac = metadata.version("rac-core")
    except metadata.PackageNotFoundError:
        rac = "unknown"
    return {"torch": str(torch.__version__), "rac-core": rac}


def capture_rng() -> dict[str, Any]:
    """This process's global RNG states (torch, CUDA, Python, NumPy) as checkpoint-safe values."""
    version, state, gauss = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "python": [version, list(state), gauss],
        "numpy": [name, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached],
    }


def restore_rng(states: dict[str, Any]) -> None:
    """Restore what :func:`capture_rng` captured."""
    torch.set_rng_state(states["torch"])
    if states["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])
    version, state, gauss = states["python"]
    random.setstate((version, tuple(state), gauss))
    name, keys, pos, has_gauss, cached = states["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))


def save_checkpoint(path: str | Path, checkpoint: Checkpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (temp file + ``os.replace``); returns ``path``."""
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "kind": checkpoint.kind,
        "spec": checkpoint.spec.to_dict(),
        "model": {k: v.detach().cpu() for k, v in checkpoint.model.items()},
        "step": int(checkpoint.step),
        "config": checkpoint.config,
        "versions": checkpoint.versions,
        "fingerprint": checkpoint.fingerprint,
        "optimizer": checkpoint.optimizer,
        "rng": checkpoint.rng,
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: the file does not exist, is truncated or corrupt, holds pickled objects
            other than tensors and plain containers, or lacks a field; the message names the file.
    """
    path = Path(path)
    data = read_weights_file(path, CheckpointError, what="checkpoint", kind="world-model checkpoint", format=CHECKPOINT_FORMAT, required=_REQUIRED,
                             map_location=map_location)
    if data["kind"] not in KINDS:
        raise CheckpointError(f"checkpoint {path} has unknown kind {data['kind']!r}; expected one of {', '.join(KINDS)}")
    try:
        spec = SVGSpec.from_dict(data["spec"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} has an invalid spec: {exc}") from None
    return Checkpoint(
        kind=data["kind"],
        spec=spec,
        model=data["model"],
        step=int(data["step"]),
        config=data["config"],
        versions=data["versions"],
        fingerprint=data["fingerprint"],
        optimizer=data["optimizer"],
        rng=data["rng"],
        path=path,
    )
