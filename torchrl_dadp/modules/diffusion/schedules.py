"""Noise schedules, computed in float64."""

from __future__ import annotations

import math

import torch

__all__ = ["cosine_beta_schedule", "linear_beta_schedule", "BETA_SCHEDULES"]


def cosine_beta_schedule(num_steps: int, s: float = 0.008) -> torch.Tensor:
    """Nichol & Dhariwal's cosine schedule, as Diffuser: ``ᾱ(t) = cos²((t/N + s)/(1 + s)·π/2)``.

    ``β_t = 1 − ᾱ_{t+1}/ᾱ_t``, clipped to ``[0, 0.999]``; float64.

    Examples:
        >>> betas = cosine_beta_schedule(20)
        >>> betas.dtype, betas.shape, bool((betas > 0).all() and (betas <= 0.999).all())
        (torch.float64, torch.Size([20]), True)
    """
    if num_steps < 1:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    x = torch.linspace(0, num_steps, num_steps + 1, dtype=torch.float64)
    alphas_cumprod = torch.cos(((x / num_steps) + s) / (1 + s) * math.pi * 0.5) ** 2
    alphas_cumprod = alphas_cumprod / alphas_cumprod[0]
    betas = 1 - (alphas_cumprod[1:] / alphas_cumprod[:-1])
    return betas.clamp(0, 0.999)


def linear_beta_schedule(
    num_steps: int, beta_start: float = 1e-4, beta_end: float = 2e-2
) -> torch.Tensor:
    """DDPM's linear schedule, float64."""
    if num_steps < 1:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    return torch.linspace(beta_start, beta_end, num_steps, dtype=torch.float64)


BETA_SCHEDULES = {"cosine": cosine_beta_schedule, "linear": linear_beta_schedule}
