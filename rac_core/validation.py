"""Shared pieces of every config model: field types that catch what would fail later, bounded
quoting of bad input, and pydantic errors as one :class:`ConfigError` naming the file and each field.

Validation is meant to catch everything that would otherwise fail at build or run time: non-finite
numbers, unknown devices, seeds the random generators cannot take, files that cannot be loaded,
sizes that would allocate absurd amounts of memory.
"""

from __future__ import annotations

import reprlib
from pathlib import Path
from typing import Annotated, Any, Mapping, TypeVar

from pydantic import AfterValidator, BaseModel, Field, FiniteFloat, ValidationError

from rac_core.yaml_files import YAMLFileError, read_yaml_mapping

__all__ = [
    "ConfigError",
    "quote",
    "validation_problems",
    "validate_model",
    "load_model_file",
    "check_device",
    "unique_names",
    "Seed",
    "SEED_MAX",
    "Device",
    "Finite",
    "PositiveFinite",
    "QUOTE_CHARS",
]

ModelT = TypeVar("ModelT", bound=BaseModel)

QUOTE_CHARS = 80
"""Longest quote of an offending input value in an error message."""
SEED_MAX = 2**32 - 1
"""Largest seed: every generator seeded from it (torch, numpy) takes it, with room for the
per-episode and per-stage offsets added to it."""
Finite = FiniteFloat
"""A float that is neither NaN nor infinite."""
PositiveFinite = Annotated[float, Field(gt=0, allow_inf_nan=False)]
"""A finite float above zero."""
Seed = Annotated[int, Field(ge=0, le=SEED_MAX, description=f"random seed, 0 to {SEED_MAX} (2**32 - 1)")]
"""A random seed in ``[0, SEED_MAX]``."""

_QUOTER = reprlib.Repr()
# Bounded while it is built: a shared (aliased) structure is never walked in full.
_QUOTER.maxlevel, _QUOTER.maxstring, _QUOTER.maxother = 3, QUOTE_CHARS, QUOTE_CHARS
_QUOTER.maxlist = _QUOTER.maxtuple = _QUOTER.maxdict = _QUOTER.maxset = 8


def quote(value: Any, limit: int = QUOTE_CHARS) -> str:
    """``repr(value)`` in at most ``limit`` characters (cut with ``...``), for quoting input in messages."""
    try:
        text = _QUOTER.repr(value)
    except Exception:  # noqa: BLE001 - a repr that fails (e.g. an int of over 4300 digits) must not hide the message
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: max(limit - 3, 1)] + "..."


def check_device(value: str) -> str:
    """``value`` if torch parses it as a device (``cpu``, ``cuda``, ``cuda:1``, ``mps``, ...).

    Whether the device exists on this machine is not checked: a config written for a GPU machine
    validates anywhere, while a misspelling fails here instead of at build time.
    """
    import torch

    try:
        torch.device(value)
    except (RuntimeError, ValueError, TypeError):
        raise ValueError(f"unknown torch device {quote(value)}; expected e.g. cpu, cuda or cuda:0") from None
    return value


Device = Annotated[str, AfterValidator(check_device), Field(description="torch device, e.g. cpu, cuda or cuda:0")]
"""A torch device string, checked by :func:`check_device`."""


def unique_names(cameras: list[Any]) -> list[Any]:
    """``cameras`` if no two share a name (images, files and views are keyed by it), else ``ValueError``."""
    names = [c.name for c in cameras]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"camera names must be unique; repeated: {quote(repeated)}")
    return cameras


class ConfigError(ValueError):
    """A config is invalid. ``problems`` holds one ``(path, message)`` per problem.

    Args:
        problems: ``(field path, message)`` pairs, e.g. ``("cost.ee_weight", "Input should be a valid number (got 'x')")``.
        source: the file (or ``<dict>``) the config came from.
    """

    def __init__(self, problems: list[tuple[str, str]], source: str = "<dict>") -> None:
        self.problems = problems
        self.source = source
        lines = [f"{path}: {message}" if path else message for path, message in problems]
        head = f"invalid config {source}" + (f" ({len(lines)} problems)" if len(lines) > 1 else "")
        super().__init__(head + ":\n  " + "\n  ".join(lines))



def validation_problems(error: ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    """``(field path, message)`` per error of ``error``, the offending input quoted by :func:`quote`.

    Args:
        error: pydantic's error.
        prefix: path of the validated section in the whole config, e.g. ``"planner"``.
    """
    out = []
    for e in error.errors(include_url=False):
        path = ".".join(str(p) for p in (prefix, *e["loc"]) if p != "")
        message = e["msg"]
        if e["type"] != "missing" and "input" in e and not isinstance(e["input"], dict):
            message += f" (got {quote(e['input'])})"
        out.append((path, message))
    return out


def validate_model(model: type[ModelT], data: Any, source: str = "<dict>", prefix: str = "", context: Any = None) -> ModelT:
    """``model.model_validate(data)``, with every problem raised as one :class:`ConfigError`.

    Args:
        model: the config model.
        data: its fields.
        source: where ``data`` came from (a file), named in the message.
        prefix: path of ``data`` in the whole config, prepended to each field path.
        context: pydantic validation context.
    """
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        raise ConfigError(validation_problems(exc, prefix), source) from None


def load_model_file(
    model: type[ModelT], path: str | Path, what: str, overrides: Mapping[str, Any] | None = None, allow_empty: bool = True
) -> ModelT:
    """A config model from a YAML file read safely (:func:`rac_core.yaml_files.read_yaml_mapping`).

    Args:
        model: the config model.
        path: the YAML file, a mapping of the model's fields.
        what: what the file is, for messages, e.g. ``"scene config"``.
        overrides: fields set on top of the file's (``None`` values ignored).
        allow_empty: whether an empty file means every default; when False it is refused.

    Raises:
        FileNotFoundError: no such file.
        ConfigError: the file cannot be read or its fields are invalid, naming the file and each field.
    """
    try:
        data = read_yaml_mapping(path, what, allow_empty=allow_empty)
    except YAMLFileError as exc:
        raise ConfigError([("", exc.problem)], str(path)) from None
    data.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return validate_model(model, data, str(path))
