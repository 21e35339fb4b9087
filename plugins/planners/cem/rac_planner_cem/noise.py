"""Gaussian noise along the planning horizon: white, or coloured with power spectrum ~ 1 / f^beta."""

from __future__ import annotations

from functools import lru_cache

import torch

__all__ = ["coloured_noise", "colouring_filter"]


def coloured_noise(
    samples: int,
    horizon: int,
    dim: int,
    beta: float,
    generator: torch.Generator,
    *,
    device: torch.device,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Unit-variance noise ``[samples, horizon, dim]``, correlated along the horizon for ``beta > 0``."""
    white = torch.randn(samples, horizon, dim, generator=generator, device=device, dtype=dtype)
    if beta == 0 or horizon == 1:
        return white
    return torch.einsum("st,nsa->nta", colouring_filter(horizon, beta, device, dtype), white)


@lru_cache(maxsize=32)
def colouring_filter(horizon: int, beta: float, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """``[T, T]`` matrix ``F`` with ``coloured[t] = sum_s white[s] F[s, t]``: the FFT filter as a matrix.

    White noise is filtered in the frequency domain by ``f^(-beta / 2)`` (so the power falls as
    ``f^-beta``; beta = 0 is white, 2 is Brownian-like) and rescaled so every step keeps unit
    variance. The zero-frequency bin gets the lowest frequency's gain: it shifts a whole sequence.
    The filter is linear, so it is built once by filtering the identity; applying it is a small
    matmul, far cheaper at planning horizons than an FFT per sampling call.
    """
    gain = torch.fft.rfftfreq(horizon, dtype=torch.float64).clamp_min(1.0 / horizon).pow(-beta / 2)
    # Parseval: the per-step variance after filtering is the mean squared gain over the full spectrum.
    full = torch.fft.fftfreq(horizon, dtype=torch.float64).abs().clamp_min(1.0 / horizon).pow(-beta / 2)
    gain = gain / full.square().mean().sqrt()
    identity = torch.eye(horizon, dtype=torch.float64)
    matrix = torch.fft.irfft(torch.fft.rfft(identity, dim=-1) * gain, n=horizon, dim=-1)
    return matrix.to(device=device, dtype=dtype)
