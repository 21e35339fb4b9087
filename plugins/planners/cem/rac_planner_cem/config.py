"""Config of the ``cem`` planner: the paper's CEM by default, iCEM through optional fields."""

from __future__ import annotations

from pydantic import Field, model_validator

from rac_core.registry import ComponentConfig

__all__ = ["CemConfig", "MAX_SAMPLES", "MAX_HORIZON", "MAX_ITERATIONS"]

# Far above any real use (the paper: 300 samples, horizon 5, 10 iterations), below populations of
# samples x horizon x images that would exhaust memory.
MAX_SAMPLES = 100_000
MAX_HORIZON = 100
MAX_ITERATIONS = 1000


class CemConfig(ComponentConfig):
    """Cross-entropy method settings. The defaults are the paper's CEM (300 x 10, top 10, horizon 5).

    Attributes:
        horizon: T, length of the planned action sequence, at most 100.
        samples: candidate sequences drawn per iteration (before any population decay), at most
            100 000.
        elites: best candidates the Gaussian is refitted to each iteration.
        iterations: refits per planning step, at most 1000.
        init_std: initial standard deviation as a fraction of each dimension's bound range.
        warm_start: start each step from the previous final mean shifted by one step (its last step
            repeated); ``reset()`` clears it.
        beta: iCEM coloured-noise exponent in [0, 6]; 0 is white noise, larger is smoother along the
            horizon (2 is Brownian-like).
        carry_over: iCEM fraction of the elites (rounded) kept into the next iteration's population
            (and, shifted, into the next step's first iteration when warm-starting).
        population_decay: iCEM factor in (0, 1] the population is multiplied by each iteration.
        min_samples: smallest population population_decay may shrink to (None: ``elites``).
        keep_best: iCEM: add the current mean and the best sequence so far to each iteration's
            population, and return the best sequence evaluated in this step instead of the final mean.
        stay: add the motionless sequence (zero displacement, clipped to the bounds) to the first
            iteration's population and return it when no sequence evaluated in the step scores
            lower: the robot holds still rather than act on a plan its model does not predict to be
            better, e.g. once the object is at its goal (closed-loop pushing otherwise overshoots).
        stay_margin: with ``stay``, the share of the motionless plan's cost a sequence must save to
            be chosen over it, in [0, 1): a learned model that predicts every candidate about as good
            as holding still (the object at its goal, pushes through it mispredicted) then holds
            still instead of acting on noise. 0 moves on any improvement.
    """

    kind: str = "cem"
    horizon: int = Field(5, ge=1, le=MAX_HORIZON)
    samples: int = Field(300, ge=1, le=MAX_SAMPLES)
    elites: int = Field(10, ge=1)
    iterations: int = Field(10, ge=1, le=MAX_ITERATIONS)
    init_std: float = Field(0.5, gt=0.0, le=1.0)
    warm_start: bool = True
    beta: float = Field(0.0, ge=0.0, le=6.0)
    carry_over: float = Field(0.0, ge=0.0, le=1.0)
    population_decay: float = Field(1.0, gt=0.0, le=1.0)
    min_samples: int | None = Field(None, ge=1)
    keep_best: bool = False
    stay: bool = False
    stay_margin: float = Field(0.0, ge=0.0, lt=1.0)

    @model_validator(mode="after")
    def _check_sizes(self) -> "CemConfig":
        if self.elites > self.samples:
            raise ValueError(f"elites ({self.elites}) must not exceed samples ({self.samples})")
        if self.min_samples is not None and not self.elites <= self.min_samples <= self.samples:
            raise ValueError(
                f"min_samples ({self.min_samples}) must lie between elites ({self.elites}) and samples ({self.samples})"
            )
        return self

    def population(self, iteration: int) -> int:
        """Fresh samples drawn in ``iteration`` (0-based), after population decay."""
        floor = self.elites if self.min_samples is None else self.min_samples
        return max(round(self.samples * self.population_decay**iteration), floor)
