"""Config of the ``mppi`` planner."""

from __future__ import annotations

from pydantic import Field, field_validator

from rac_core.registry import ComponentConfig
from rac_core.validation import quote

__all__ = ["MppiConfig", "MAX_SAMPLES", "MAX_HORIZON", "MAX_ITERATIONS"]

# Far above any real use (300 samples, horizon 5), below populations of samples x horizon x images
# that would exhaust memory.
MAX_SAMPLES = 100_000
MAX_HORIZON = 100
MAX_ITERATIONS = 1000


class MppiConfig(ComponentConfig):
    """Model predictive path integral settings.

    Attributes:
        horizon: T, length of the planned action sequence, at most 100.
        samples: perturbed sequences scored per iteration, at most 100 000.
        iterations: mean updates per planning step (1 is classic MPPI, relying on the warm start),
            at most 1000.
        temperature: lambda, relative to the spread (max - min) of the costs in each population, so
            it does not depend on the cost's units: 0.1 gives a sample 10% of the spread worse than
            the best ``e^-1`` of its weight. Finite, positive.
        sigma: noise standard deviation as a fraction of each dimension's bound range; one value
            for all dimensions or one per dimension.
        smoothing: moving-average window along the horizon applied to the noise (1: white noise);
            the noise keeps its per-step standard deviation. At most 100.
        warm_start: start each step from the previous mean shifted by one step (its last step
            repeated); ``reset()`` clears it.
    """

    kind: str = "mppi"
    horizon: int = Field(5, ge=1, le=MAX_HORIZON)
    samples: int = Field(300, ge=2, le=MAX_SAMPLES)
    iterations: int = Field(1, ge=1, le=MAX_ITERATIONS)
    temperature: float = Field(0.1, gt=0.0, allow_inf_nan=False)
    sigma: float | tuple[float, ...] = 0.25
    smoothing: int = Field(1, ge=1, le=MAX_HORIZON)
    warm_start: bool = True

    @field_validator("sigma")
    @classmethod
    def _check_sigma(cls, value: float | tuple[float, ...]) -> float | tuple[float, ...]:
        values = (value,) if isinstance(value, (int, float)) else value
        if not values or any(not 0.0 < v <= 1.0 for v in values):
            raise ValueError(f"sigma must be fractions of the bound range in (0, 1], got {quote(value)}")
        return value
