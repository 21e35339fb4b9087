"""Confidence intervals for success rates and the exact McNemar test for paired controllers."""

from __future__ import annotations

import math

__all__ = ["exact_mcnemar", "wilson_interval"]


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of a success rate.

    Chosen over the normal approximation because it stays inside [0, 1] and is sensible at 0 or
    ``trials`` successes, which small control studies hit often.
    """
    if trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be in [0, {trials}], got {successes}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    z = _normal_quantile(0.5 + confidence / 2)
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def exact_mcnemar(only_first: int, only_second: int) -> float:
    """Two-sided exact McNemar p-value for two controllers run on the same instances.

    Args:
        only_first: instances the first controller solved and the second did not.
        only_second: instances the second solved and the first did not.

    Under the null hypothesis each discordant instance is a fair coin, so the p-value is the
    two-sided binomial tail of the smaller count among ``n = only_first + only_second`` (1 when
    there is no discordant instance). Exact, as small control studies need.
    """
    if only_first < 0 or only_second < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_first} and {only_second}")
    n = only_first + only_second
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(only_first, only_second) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def _normal_quantile(q: float) -> float:
    """Standard normal quantile by bisection on erf (exact enough, no scipy needed)."""
    low, high = -10.0, 10.0
    for _ in range(100):
        mid = (low + high) / 2
        if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < q:
            low = mid
        else:
            high = mid
    return (low + high) / 2
