"""The Gaussian diffusion process over trajectories (paper §3.2, Eqs. 3–4, 21).

Three pieces, each usable alone:

* :class:`DiffusionProcess`: the schedule as float32 buffers (computed in
  float64; names as Diffuser's), ``q_sample``, the posterior
  ``q(τ^{i-1} | τ^i, τ^0)`` and the model's reverse mean/variance. It owns no
  network.
* :class:`DDPMSampler` / :class:`DDIMSampler`: the reverse steps
  ``(i, i_prev)`` and, for a model output, the mean μ and variance Σ of
  ``p(τ^{i_prev} | τ^i)``. DDIM (Song et al. 2021) uses fewer steps than
  training; ``eta`` scales its noise (``eta = 1`` is DDPM-like).
* :func:`sample_loop`: the one reverse loop. Each step computes μ, Σ from the
  denoiser, lets an optional ``guide`` move the mean (DADP's Eq. 19 acts on
  μ), draws ``τ^{i-1} ~ N(μ, Σ)``, then re-imposes the inpainting constraints
  (Eq. 20) — they hold exactly after every step. A ``pre_guide`` acting on
  the noisy sample before the denoiser serves Diffuser's original rule; an
  ``x0_hook`` may replace the predicted τ̂^0 before the step's mean is formed
  (feasibility inside the loop) and a ``refine`` callable acts on the finished
  plan (a final projection).
"""

from __future__ import annotations

import abc
import contextlib
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from torchrl_dadp.modules.diffusion.schedules import BETA_SCHEDULES
from torchrl_dadp.modules.layout import Inpainting

__all__ = [
    "DiffusionProcess",
    "DDPMSampler",
    "DDIMSampler",
    "Inpainting",
    "sample_loop",
    "extract",
    "SampleOutput",
    "StepContext",
]


def extract(values: torch.Tensor, t: torch.Tensor, x_shape: torch.Size) -> torch.Tensor:
    """``values[t]`` reshaped to broadcast against ``x`` (``t`` is ``[*batch]``)."""
    out = values.gather(0, t.reshape(-1)).reshape(t.shape)
    return out.reshape(*t.shape, *([1] * (len(x_shape) - t.ndim)))


class DiffusionProcess(nn.Module):
    """A discrete Gaussian diffusion with ``num_steps`` steps.

    Keyword Args:
        num_steps (int): training diffusion steps N. Defaults to ``20``.
        beta_schedule (str): ``"cosine"`` (Diffuser's) or ``"linear"``.
        prediction_type (str): what the network predicts: ``"epsilon"`` (the
            noise, Eq. 21; default) or ``"sample"`` (τ^0, Diffuser's
            ``predict_epsilon=False``).
        clip_denoised (bool): clamp the predicted τ^0 to ``[-clip_range, clip_range]``
            (Diffuser's Maze2D setting with Limits normalization). Defaults to ``False``.

    Buffers (float32): ``betas``, ``alphas_cumprod``, ``alphas_cumprod_prev``,
    ``sqrt_alphas_cumprod``, ``sqrt_one_minus_alphas_cumprod``,
    ``sqrt_recip_alphas_cumprod``, ``sqrt_recipm1_alphas_cumprod``,
    ``posterior_variance``, ``posterior_log_variance_clipped``,
    ``posterior_mean_coef1``, ``posterior_mean_coef2``.

    Examples:
        >>> process = DiffusionProcess(num_steps=10)
        >>> x0 = torch.randn(4, 8, 3)
        >>> t = torch.full((4,), 9)
        >>> x_t = process.q_sample(x0, t, torch.randn_like(x0))
        >>> x_t.shape
        torch.Size([4, 8, 3])
    """

    def __init__(
        self,
        *,
        num_steps: int = 20,
        beta_schedule: str = "cosine",
        prediction_type: Literal["epsilon", "sample"] = "epsilon",
        clip_denoised: bool = False,
        clip_range: float = 1.0,
    ):
        super().__init__()
        if not isinstance(num_steps, int) or num_steps < 1:
            raise ValueError(f"num_steps must be a positive int, got {num_steps!r}")
        if beta_schedule not in BETA_SCHEDULES:
            raise ValueError(
                f"unknown beta_schedule {beta_schedule!r}; expected one of {sorted(BETA_SCHEDULES)}"
            )
        if prediction_type not in ("epsilon", "sample"):
            raise ValueError(
                f"prediction_type must be 'epsilon' or 'sample', got {prediction_type!r}"
            )
        self.num_steps = num_steps
        self.beta_schedule = beta_schedule
        self.prediction_type = prediction_type
        self.clip_denoised = clip_denoised
        self.clip_range = clip_range

        betas = BETA_SCHEDULES[beta_schedule](num_steps)
        alphas = 1.0 - betas
        ac = torch.cumprod(alphas, 0)
        ac_prev = torch.cat([torch.ones(1, dtype=torch.float64), ac[:-1]])
        posterior_variance = betas * (1.0 - ac_prev) / (1.0 - ac)
        buffers = {
            "betas": betas,
            "alphas_cumprod": ac,
            "alphas_cumprod_prev": ac_prev,
            "sqrt_alphas_cumprod": ac.sqrt(),
            "sqrt_one_minus_alphas_cumprod": (1.0 - ac).sqrt(),
            "sqrt_recip_alphas_cumprod": (1.0 / ac).sqrt(),
            "sqrt_recipm1_alphas_cumprod": (1.0 / ac - 1).sqrt(),
            "posterior_variance": posterior_variance,
            "posterior_log_variance_clipped": posterior_variance.clamp_min(1e-20).log(),
            "posterior_mean_coef1": betas * ac_prev.sqrt() / (1.0 - ac),
            "posterior_mean_coef2": (1.0 - ac_prev) * alphas.sqrt() / (1.0 - ac),
        }
        for name, value in buffers.items():
            self.register_buffer(name, value.to(torch.float32))

    def extra_repr(self) -> str:
        return (
            f"num_steps={self.num_steps}, beta_schedule={self.beta_schedule!r}, "
            f"prediction_type={self.prediction_type!r}, clip_denoised={self.clip_denoised}"
        )

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """``τ^i = √ᾱ_i τ^0 + √(1 − ᾱ_i) ε``."""
        return (
            extract(self.sqrt_alphas_cumprod, t, x0.shape) * x0
            + extract(self.sqrt_one_minus_alphas_cumprod, t, x0.shape) * noise
        )

    def training_target(self, x0: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """What the network regresses: ``ε`` or ``τ^0``."""
        return noise if self.prediction_type == "epsilon" else x0

    def predict_start(
        self, x_t: torch.Tensor, t: torch.Tensor, model_output: torch.Tensor
    ) -> torch.Tensor:
        """``τ̂^0`` from the model output (clamped when ``clip_denoised``)."""
        if self.prediction_type == "epsilon":
            x0 = (
                extract(self.sqrt_recip_alphas_cumprod, t, x_t.shape) * x_t
                - extract(self.sqrt_recipm1_alphas_cumprod, t, x_t.shape) * model_output
            )
        else:
            x0 = model_output
        if self.clip_denoised:
            x0 = x0.clamp(-self.clip_range, self.clip_range)
        return x0

    def predict_noise(self, x_t: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """``ε̂ = (τ^i / √ᾱ_i − τ̂^0) / √(1/ᾱ_i − 1)``."""
        return (extract(self.sqrt_recip_alphas_cumprod, t, x_t.shape) * x_t - x0) / extract(
            self.sqrt_recipm1_alphas_cumprod, t, x_t.shape
        )

    def q_posterior(self, x0: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor):
        """Mean, variance and clipped log-variance of ``q(τ^{i-1} | τ^i, τ^0)``."""
        mean = (
            extract(self.posterior_mean_coef1, t, x_t.shape) * x0
            + extract(self.posterior_mean_coef2, t, x_t.shape) * x_t
        )
        return (
            mean,
            extract(self.posterior_variance, t, x_t.shape),
            extract(self.posterior_log_variance_clipped, t, x_t.shape),
        )


@dataclass
class ReverseStep:
    """One reverse step of a sampler: the mean μ and variance of τ^{i-1}, the predicted τ̂^0 and
    the Σ^i that scales guidance (Eq. 19: τ^{i-1} ~ N(μ + αΣ^i g, Σ^i))."""

    mean: torch.Tensor
    variance: torch.Tensor
    x0: torch.Tensor
    guide_variance: torch.Tensor


def final_step_variance(process: DiffusionProcess, like: torch.Tensor) -> torch.Tensor:
    """The clipped posterior variance of the last reverse step (improved DDPM's convention).

    The posterior variance of step 0 is exactly 0 (``ᾱ_{-1} = 1``), so a guide scaled by it
    never acts on the finished plan. Improved DDPM (Nichol & Dhariwal 2021) clips the log
    variance of step 0 to step 1's; this is that value, broadcast like ``like``.
    (jannerm/diffuser clamps it at 1e-20 instead, which leaves its final step unguided too.)
    """
    index = min(1, process.num_steps - 1)
    return process.posterior_variance[index].expand_as(like)


class Sampler(abc.ABC):
    """A reverse chain over a trained :class:`DiffusionProcess`: :meth:`steps` lists its
    ``(t, t_prev)`` pairs (``t_prev = -1``: the last), :meth:`step_from_x0` gives the
    :class:`ReverseStep` for a predicted τ̂^0, and :meth:`step` the one for the denoiser's
    output (τ̂^0 or ε̂, by the process's ``prediction_type``)."""

    process: DiffusionProcess

    @abc.abstractmethod
    def steps(self) -> list[tuple[int, int]]:
        """The reverse steps' ``(t, t_prev)`` pairs, in order (``t_prev = -1``: the last)."""

    @abc.abstractmethod
    def step_from_x0(self, x0, x_t, t: torch.Tensor, t_prev: int) -> ReverseStep:
        """The :class:`ReverseStep` from ``x_t`` at ``t`` to ``t_prev`` for a predicted τ̂^0."""

    def step(self, model_output, x_t, t: torch.Tensor, t_prev: int) -> ReverseStep:
        """The :class:`ReverseStep` for the denoiser's output (τ̂^0 or ε̂, by ``prediction_type``)."""
        return self.step_from_x0(self.process.predict_start(x_t, t, model_output), x_t, t, t_prev)


class DDPMSampler(Sampler):
    """Ancestral DDPM steps ``N-1, …, 0`` with the posterior variance (Diffuser's ``p_sample``).

    Σ^i is the posterior variance (``exp(posterior_log_variance_clipped)``);
    the last step adds no noise.
    """

    def __init__(self, process: DiffusionProcess):
        self.process = process

    def steps(self) -> list[tuple[int, int]]:
        n = self.process.num_steps
        return [(i, i - 1) for i in range(n - 1, -1, -1)]

    def step_from_x0(self, x0, x_t, t: torch.Tensor, t_prev: int) -> ReverseStep:
        """The step's mean and variance for a given τ̂^0 (the posterior ``q(τ^{i-1} | τ^i, τ̂^0)``)."""
        mean, _, log_var = self.process.q_posterior(x0, x_t, t)
        variance = log_var.exp() if t_prev >= 0 else torch.zeros_like(log_var)
        return ReverseStep(mean, variance, x0, variance)


class DDIMSampler(Sampler):
    """DDIM steps on an evenly spaced subsequence of the training steps.

    Args:
        process: the trained :class:`DiffusionProcess`.

    Keyword Args:
        num_steps (int): sampling steps (≤ training steps).
        eta (float): noise scale; ``0`` is deterministic DDIM, ``1`` matches
            DDPM's posterior variance on the full schedule.
    """

    def __init__(
        self, process: DiffusionProcess, *, num_steps: int | None = None, eta: float = 0.0
    ):
        n = process.num_steps
        num_steps = n if num_steps is None else num_steps
        if not 1 <= num_steps <= n:
            raise ValueError(f"DDIM num_steps must be in [1, {n}], got {num_steps}")
        if eta < 0:
            raise ValueError(f"eta must be non-negative, got {eta}")
        self.process = process
        self.eta = eta
        self.timesteps = sorted(
            {round(v) for v in torch.linspace(0, n - 1, num_steps).tolist()}, reverse=True
        )

    def steps(self) -> list[tuple[int, int]]:
        ts = self.timesteps
        return [(t, ts[k + 1] if k + 1 < len(ts) else -1) for k, t in enumerate(ts)]

    def step_from_x0(self, x0, x_t, t: torch.Tensor, t_prev: int) -> ReverseStep:
        """The jump's mean and variance for a given τ̂^0 (ε̂ re-derived from it)."""
        p = self.process
        eps = p.predict_noise(x_t, t, x0)
        ab = extract(p.alphas_cumprod, t, x_t.shape)
        ab_prev = (
            extract(p.alphas_cumprod, torch.full_like(t, t_prev), x_t.shape)
            if t_prev >= 0
            else torch.ones_like(ab)
        )
        # σ² of the jump at eta = 1 (the DDPM posterior variance on the full schedule)
        full = (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
        variance = self.eta**2 * full
        mean = ab_prev.sqrt() * x0 + (1 - ab_prev - variance).clamp_min(0).sqrt() * eps
        # guidance is scaled by the eta = 1 variance, so it still acts when eta = 0
        return ReverseStep(mean, variance, x0, full)


@dataclass
class StepContext:
    """What one reverse step offers a guide besides ``(μ, Σ^i, i)`` (the options of
    :class:`~torchrl_dadp.modules.DADPGuide`). A guide receives it as ``context=`` when it
    has ``uses_context = True``.

    Attributes:
        x: τ^i, the sample the denoiser saw.
        x0: τ̂^0 predicted from it, with the constraints imposed.
        final: whether this is the last reverse step (it returns the plan).
        final_variance: the clipped variance of the last step (:func:`final_step_variance`).
        predict_x0: ``τ^i ↦ τ̂^0`` (runs the denoiser; differentiable when called under
            ``torch.enable_grad``), for guidance through the denoiser.
        project: re-imposes the constraints (Eq. 20).
    """

    x: torch.Tensor
    x0: torch.Tensor
    final: bool
    final_variance: torch.Tensor
    predict_x0: Callable[[torch.Tensor], torch.Tensor]
    project: Callable[[torch.Tensor], torch.Tensor]


@dataclass
class SampleOutput:
    """Result of :func:`sample_loop`: the final τ^0, and the chain when asked for."""

    trajectory: torch.Tensor
    chain: list[torch.Tensor] | None = None


MeanGuide = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def sample_loop(
    denoiser: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    sampler: Sampler,
    shape: torch.Size | tuple[int, ...],
    *,
    conditioning: Inpainting | None = None,
    guide: MeanGuide | None = None,
    pre_guide: Callable[..., torch.Tensor] | None = None,
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
    return_chain: bool = False,
    init: torch.Tensor | None = None,
    start_step: int | None = None,
    x0_hook: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    refine: Callable[[torch.Tensor, Callable], torch.Tensor] | None = None,
) -> SampleOutput:
    """Reverse diffusion from ``N(0, I)`` (Algorithm 1, lines 2–11).

    At each step: ``μ, Σ`` from the denoiser (line 4); the inpainting constraints
    imposed on μ (Eq. 20 applied to the mean, so the guide sees the true s_0 and
    s_T); ``μ ← guide(μ, Σ^i, i)`` if given (lines 5–8, e.g. ``μ + αΣ^i g``; for
    DDIM Σ^i is the step's variance at ``eta = 1``, so guidance acts for any eta);
    ``τ^{i-1} = μ + √Σ·z`` (line 9); inpainting re-imposed (line 10). ``pre_guide(τ^i, i, project)`` runs before
    the denoiser (Diffuser's gradient steps on the noisy sample; ``project``
    re-imposes the constraints between its inner steps).

    Warm start (``init`` and ``start_step``): instead of pure noise, start from
    ``init`` noised to step ``start_step`` by ``q_sample`` and run only the
    sampler's steps at or below it (SDEdit-style partial re-noising; a
    replanning planner passes its previous plan shifted by the executed steps).

    Options beyond the paper (all off by default): ``x0_hook(τ̂^0, i) -> τ̂^0`` replaces the
    predicted clean plan before the step's mean is formed from it (e.g.
    :class:`~torchrl_dadp.modules.ModelRollout`: the states of τ̂^0 by a rollout of its actions
    through the forward model), the constraints re-imposed after it; ``refine(τ^0, project)``
    acts on the finished plan (e.g. :class:`~torchrl_dadp.modules.ConsistencyProjection`). A
    guide with ``uses_context = True`` is called as ``guide(μ, Σ^i, i, context=StepContext)``.

    Args:
        denoiser: ``(x, t) -> model output``.
        sampler: a :class:`DDPMSampler` or :class:`DDIMSampler`.
        shape: ``[*batch, horizon, transition_dim]``.
    """
    process = sampler.process
    device = device if device is not None else process.betas.device
    steps = sampler.steps()
    if init is not None:
        if start_step is None or not 0 <= start_step < process.num_steps:
            raise ValueError(
                f"a warm start needs 0 <= start_step < {process.num_steps}, got {start_step}"
            )
        if tuple(init.shape) != tuple(shape):
            raise ValueError(f"init has shape {tuple(init.shape)}, expected {tuple(shape)}")
        steps = [(i, i_prev) for i, i_prev in steps if i <= start_step]
        start = steps[0][0]
        noise = torch.randn(shape, generator=generator, device=device, dtype=process.betas.dtype)
        t0 = torch.full(tuple(shape[:-2]), start, device=device, dtype=torch.long)
        x = process.q_sample(init.to(device, process.betas.dtype), t0, noise)
    else:
        x = torch.randn(shape, generator=generator, device=device, dtype=process.betas.dtype)
    if conditioning is not None:
        x = conditioning.apply(x)

    def project(v: torch.Tensor) -> torch.Tensor:
        return conditioning.apply(v) if conditioning is not None else v

    chain = [x] if return_chain else None
    batch = tuple(shape[:-2])
    # a guide that can defer its finite-gradient checks reports once per chain (one host sync)
    checks = guide.deferred() if hasattr(guide, "deferred") else contextlib.nullcontext()
    with checks:
        for i, i_prev in steps:
            t = torch.full(batch, i, device=device, dtype=torch.long)
            if pre_guide is not None:
                x = project(pre_guide(x, t, project))
            out = sampler.step(denoiser(x, t), x, t, i_prev)
            if x0_hook is not None:
                out = sampler.step_from_x0(project(x0_hook(project(out.x0), t)), x, t, i_prev)
            # Eq. 20 on μ before g: the denoiser's output at the conditioned entries is never
            # trained (zero loss weight), so an unconditioned μ carries a wrong s_0 (and s_T) into
            # E's first (and last) transition and would pull a_0 towards consistency with it
            mean = project(out.mean)
            if guide is not None and getattr(guide, "uses_context", False):
                context = StepContext(
                    x=x,
                    x0=project(out.x0),
                    final=i_prev < 0,
                    final_variance=final_step_variance(process, out.guide_variance),
                    predict_x0=functools.partial(_predict_x0, denoiser, process, t, project),
                    project=project,
                )
                mean = guide(mean, out.guide_variance, t, context=context)
            elif guide is not None:
                mean = guide(mean, out.guide_variance, t)
            if i_prev >= 0:
                noise = torch.randn(x.shape, generator=generator, device=device, dtype=x.dtype)
                x = mean + out.variance.sqrt() * noise
            else:
                x = mean
            if conditioning is not None:
                x = conditioning.apply(x)
            if chain is not None:
                chain.append(x)
    if refine is not None:
        x = project(refine(x, project))
        if chain is not None:
            chain.append(x)
    return SampleOutput(x, chain)


def _predict_x0(denoiser, process, t, project, x):
    return project(process.predict_start(x, t, denoiser(x, t)))
