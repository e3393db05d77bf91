"""DADP guidance: return and dynamics-alignment terms and the guided mean (paper Eqs. 16–19).

Everything here works on normalized trajectories ``[*batch, horizon, transition_dim]``
packed by a :class:`~torchrl_dadp.modules.TransitionLayout`, the space the
diffusion model and the VAEs share (open point 5). A window of ``H`` steps
holds ``T = H − 1`` transitions ``(s_t, a_t, s_{t+1})``.

* :class:`DynamicsEnergy`: ``E^F = Σ_t γ_t ‖M_f(s_t, a_t) − s_{t+1}‖²`` (Eq. 16) or
  ``E^I = Σ_t γ_t ‖M_i(s_t, s_{t+1}) − a_t‖²`` (Eq. 17); ``γ_t = 1`` by default
  (the paper), or the inverse predictive variance of the VAE (the paper's
  future work).
* :class:`DADPGuide`: ``g = ∇_μ(λJ(μ) − β_F E^F(μ) − β_I E^I(μ))`` (Eq. 18) and the
  guided mean ``μ + αΣ^i g`` (Eq. 19). The gradient is taken with respect to
  the denoised mean μ (Algorithm 1, line 8), not through the denoiser: μ is
  detached first. ``β = 0`` and ``λ = 0`` leave μ untouched (plain Diffuser).
  Options beside the paper's form (which stays the default, ``schedule="paper"``,
  ``target="mean"``, one gradient step, no guidance of the final step): a gated or
  bounded strength, guidance of the predicted clean plan τ̂^0 (with or without the
  gradient through the denoiser), several inner steps, and the final step guided with the
  clipped variance (docs/alignment.md measures each).
* :func:`energy_curvature` / :func:`stable_max_variance`: the largest curvature of E at a
  plan and the largest Σ for which a guided step on it stays stable (the ``"bounded"``
  schedule's rule).
"""

from __future__ import annotations

import copy
import warnings
from typing import Literal

import torch
from torch import nn

from torchrl_dadp.modules.defaults import PLANNER
from torchrl_dadp.modules.diffusion.process import StepContext
from torchrl_dadp.modules.layout import TransitionLayout
from torchrl_dadp.modules.models.dynamics_vae import DynamicsVAE
from torchrl_dadp.modules.models.temporal_unet import ReturnPredictor

__all__ = [
    "DynamicsEnergy",
    "DADPGuide",
    "DiffuserValueGuide",
    "VARIANTS",
    "SCHEDULES",
    "TARGETS",
    "make_guide",
    "energy_curvature",
    "stable_max_variance",
]

SCHEDULES = ("paper", "gated", "bounded")
TARGETS = ("mean", "x0", "x0-denoiser")


class DynamicsEnergy(nn.Module):
    """The dynamics inconsistency of planned trajectories under a learned VAE (Eqs. 16–17).

    Args:
        vae (DynamicsVAE): a forward (E^F) or inverse (E^I) dynamics VAE.
        layout (TransitionLayout): how trajectories are packed.

    Keyword Args:
        weighting (str): ``"uniform"`` (γ_t = 1, default) or ``"variance"``
            (γ_t = 1 / mean predictive variance of step t, normalized to mean 1
            over the window; the paper's future work).
        dtype (torch.dtype, optional): run the VAE's MLPs in this precision (e.g.
            ``torch.bfloat16``, AMX on recent Xeons), on a copy that follows the VAE's
            weights (refreshed when a weight changes); inputs, residuals and the energy
            stay in the trajectory's dtype. ``None`` (default): the VAE as it is.
            ``python benchmarks/bench_planner.py`` measures it.

    Examples:
        >>> from torchrl_dadp.modules import ForwardDynamicsVAE, TransitionLayout
        >>> energy = DynamicsEnergy(ForwardDynamicsVAE(4, 2), TransitionLayout(4, 2))
        >>> energy(torch.randn(3, 8, 6)).shape, energy.per_step(torch.randn(3, 8, 6)).shape
        (torch.Size([3]), torch.Size([3, 7]))
    """

    def __init__(
        self,
        vae: DynamicsVAE,
        layout: TransitionLayout,
        *,
        weighting: Literal["uniform", "variance"] = "uniform",
        dtype: torch.dtype | None = None,
    ):
        super().__init__()
        if dtype is not None and not (isinstance(dtype, torch.dtype) and dtype.is_floating_point):
            raise ValueError(f"dtype must be a floating torch.dtype or None, got {dtype!r}")
        layout.check_vae(vae)
        if weighting not in ("uniform", "variance"):
            raise ValueError(f"weighting must be 'uniform' or 'variance', got {weighting!r}")
        self.vae = vae
        self.layout = layout
        self.weighting = weighting
        self.kind = vae.kind
        self.dtype = dtype
        self._copy: list = []  # [(weights key, VAE copy in dtype)]; a list, so not a submodule

    def _transitions(self, x: torch.Tensor):
        obs, act = self.layout.unpack(x)
        return obs[..., :-1, :], act[..., :-1, :], obs[..., 1:, :]

    def _vae_in_dtype(self) -> DynamicsVAE:
        """The VAE's copy in ``self.dtype``, made again whenever a weight of the VAE changed."""
        key = tuple((p.device, p.data_ptr(), p._version) for p in self.vae.parameters())
        if not self._copy or self._copy[0][0] != key:
            low = copy.deepcopy(self.vae).to(self.dtype).requires_grad_(False)
            self._copy[:] = [(key, low)]
        return self._copy[0][1]

    def per_step(self, x: torch.Tensor) -> torch.Tensor:
        """``‖M(·) − target‖²`` per transition, ``[*batch, horizon − 1]``."""
        s, a, s_next = self._transitions(x)
        if self.dtype is None or self.dtype == x.dtype:
            return self.vae.energy_residual(s, a, s_next).pow(2).sum(-1)
        inputs, _ = self.vae.inputs_targets(s, a, s_next)
        decoded = self._vae_in_dtype().decoded_mean(inputs.to(self.dtype)).to(x.dtype)
        target = s_next if self.kind == "forward" else a
        return (self.vae.to_prediction(decoded, s, a) - target).pow(2).sum(-1)

    def weights(self, x: torch.Tensor) -> torch.Tensor | None:
        """γ_t (``None`` for uniform weights)."""
        if self.weighting == "uniform":
            return None
        s, a, s_next = self._transitions(x)
        inputs, _ = self.vae.inputs_targets(s, a, s_next)
        with torch.no_grad():
            inv = 1.0 / self.vae.decoded_variance(inputs).mean(-1)
        return inv / inv.mean(-1, keepdim=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``E(τ) = Σ_t γ_t ‖·‖²``, ``[*batch]``."""
        e = self.per_step(x)
        w = self.weights(x)
        return (e if w is None else e * w).sum(-1)


class DADPGuide(nn.Module):
    """Eq. 18–19: ``μ ← μ + α Σ^i ∇_μ(λJ(μ, i) − β_F E^F(μ) − β_I E^I(μ))``.

    Called by :func:`~torchrl_dadp.modules.sample_loop` as ``guide(μ, Σ^i, i)``.
    J is evaluated at the noise level of ``τ^{i−1}`` (step ``max(i − 1, 0)``),
    since μ is the mean of ``τ^{i−1}``. Non-finite gradients are zeroed with a
    warning (counted in ``skipped``), so a diverged model never poisons a plan.

    Keyword Args:
        return_predictor (ReturnPredictor, optional): J; needed when ``lam > 0``.
        forward_energy, inverse_energy (DynamicsEnergy, optional): E^F, E^I;
            needed when their β is positive. Both may be set (the paper's open
            question of combining F and I).
        alpha (float): step size α. Defaults to ``1.0`` (the paper's).
        lam (float): return weight λ. Defaults to ``0.0``.
        beta_forward, beta_inverse (float): alignment weights. Default to ``0.0``.
        compile (bool or dict): compute g with ``torch.compile(torch.func.grad(objective))``
            (a dict is passed to ``torch.compile`` as keyword arguments). Compiling costs seconds
            to minutes at the first call of each batch shape; on a 2-core CPU it pays off at batch 1
            only (``python benchmarks/bench_compile.py``). Defaults to ``False`` (eager autograd).
        schedule (str): the strength of step i. ``"paper"`` (default): αΣ^i (Eq. 19).
            ``"gated"``: αΣ^i at the last ``gate_steps`` diffusion steps (``i < gate_steps``), 0
            before. ``"bounded"``: α·min(Σ^i, ``max_variance``), so that a strong β stays stable at
            high noise (:func:`stable_max_variance` gives the bound for a β).
        gate_steps (int): the ``"gated"`` schedule's number of guided steps.
        max_variance (float): the ``"bounded"`` schedule's bound on Σ^i.
        target (str): where the objective is evaluated. ``"mean"`` (default, Algorithm 1): at μ.
            ``"x0"``: at the predicted clean plan τ̂^0 of the step (the space the VAEs and J were
            trained on), the gradient applied to μ. ``"x0-denoiser"``: the gradient of the
            objective of τ̂^0(τ^i) with respect to τ^i, through the denoiser (diffusion posterior
            sampling, Chung et al. 2023); one backward pass through the denoiser per step.
        n_guide_steps (int): gradient steps per denoising step, each at the moved mean with the
            constraints re-imposed (jannerm/diffuser's ``n_guide_steps``). Defaults to ``1``.
        final_step (str): ``"zero"`` (default): the last step's variance is 0, so the finished
            plan is not guided. ``"clipped"``: the last step is guided with improved DDPM's clipped
            variance (Σ of step 1; ``torchrl_dadp.modules.diffusion.final_step_variance``).
        max_shift (float or None): a bound on each entry of one guided step αΣ^i g, in the
            model's normalized units. ``None`` (default: the paper's form, Eq. 19) leaves it
            unbounded. A bound keeps a finite but huge gradient (an untrained VAE, a large α·β)
            from throwing the plan to values the next denoising step turns into inf or NaN. It
            is an option, not the default: at the shipped settings the largest entry is 0.1–3.4
            units (it never binds), and where steps grow larger the plan has already diverged
            and no bound from 10 to 1000 restored its score (docs/reliability.md).

    Examples:
        >>> from torchrl_dadp.modules import ForwardDynamicsVAE, TransitionLayout
        >>> layout = TransitionLayout(4, 2)
        >>> guide = DADPGuide(forward_energy=DynamicsEnergy(ForwardDynamicsVAE(4, 2), layout), beta_forward=0.5)
        >>> mu = torch.randn(2, 8, 6)
        >>> new = guide(mu, torch.full((2, 1, 1), 0.1), torch.tensor([3, 3]))
        >>> new.shape, bool((new != mu).any())
        (torch.Size([2, 8, 6]), True)
    """

    def __init__(
        self,
        *,
        return_predictor: ReturnPredictor | None = None,
        forward_energy: DynamicsEnergy | None = None,
        inverse_energy: DynamicsEnergy | None = None,
        alpha: float = PLANNER.alpha,
        lam: float = PLANNER.lam,
        beta_forward: float = 0.0,
        beta_inverse: float = 0.0,
        compile: bool | dict = PLANNER.compile,
        schedule: Literal["paper", "gated", "bounded"] = PLANNER.schedule,
        gate_steps: int | None = None,
        max_variance: float | None = None,
        target: Literal["mean", "x0", "x0-denoiser"] = PLANNER.guide_target,
        n_guide_steps: int = PLANNER.n_guide_steps,
        final_step: Literal["zero", "clipped"] = PLANNER.final_step,
        max_shift: float | None = None,
    ):
        super().__init__()
        if max_shift is not None and not (
            isinstance(max_shift, (int, float)) and 0 < max_shift < float("inf")
        ):
            raise ValueError(
                f"max_shift must be a positive finite number or None, got {max_shift!r}"
            )
        self.max_shift = max_shift
        if schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {list(SCHEDULES)}, got {schedule!r}")
        if schedule == "gated" and not (isinstance(gate_steps, int) and gate_steps >= 1):
            raise ValueError(f"schedule='gated' needs gate_steps >= 1, got {gate_steps!r}")
        if schedule == "bounded" and not (
            isinstance(max_variance, (int, float)) and 0 < max_variance < float("inf")
        ):
            raise ValueError(
                f"schedule='bounded' needs a positive max_variance, got {max_variance!r}"
            )
        if target not in TARGETS:
            raise ValueError(f"target must be one of {list(TARGETS)}, got {target!r}")
        if not (isinstance(n_guide_steps, int) and n_guide_steps >= 1):
            raise ValueError(f"n_guide_steps must be an int >= 1, got {n_guide_steps!r}")
        if final_step not in ("zero", "clipped"):
            raise ValueError(f"final_step must be 'zero' or 'clipped', got {final_step!r}")
        if target == "x0-denoiser" and compile:
            raise ValueError(
                "compile=True does not apply to target='x0-denoiser' (the denoiser is in the graph)"
            )
        self.schedule, self.gate_steps, self.max_variance = schedule, gate_steps, max_variance
        self.target, self.n_guide_steps, self.final_step = target, n_guide_steps, final_step
        if not isinstance(compile, (bool, dict)):
            raise ValueError(
                f"compile must be a bool or a dict of torch.compile options, got {compile!r}"
            )
        self.compile_options = ({} if compile is True else compile) if compile else None
        self._compiled_grad = None
        for name, value in (
            ("alpha", alpha),
            ("lam", lam),
            ("beta_forward", beta_forward),
            ("beta_inverse", beta_inverse),
        ):
            if not (
                isinstance(value, (int, float))
                and value >= 0
                and value == value
                and value != float("inf")
            ):
                raise ValueError(f"{name} must be a finite non-negative number, got {value!r}")
        for name, weight, module in (
            ("lam", lam, return_predictor),
            ("beta_forward", beta_forward, forward_energy),
            ("beta_inverse", beta_inverse, inverse_energy),
        ):
            if weight > 0 and module is None:
                raise ValueError(
                    f"{name}={weight} > 0 needs its model (return_predictor / forward_energy / inverse_energy)"
                )
        if forward_energy is not None and forward_energy.kind != "forward":
            raise ValueError("forward_energy must wrap a ForwardDynamicsVAE")
        if inverse_energy is not None and inverse_energy.kind != "inverse":
            raise ValueError("inverse_energy must wrap an InverseDynamicsVAE")
        self.return_predictor = return_predictor
        self.forward_energy = forward_energy
        self.inverse_energy = inverse_energy
        self.alpha, self.lam, self.beta_forward, self.beta_inverse = (
            float(alpha),
            float(lam),
            float(beta_forward),
            float(beta_inverse),
        )
        self.skipped = 0
        self._pending: torch.Tensor | None = None  # non-finite rows not yet reported (no host sync)
        self._deferred = False

    def deferred(self) -> _DeferredChecks:
        """Context in which non-finite gradients are counted on the device and reported once, at exit.

        :func:`~torchrl_dadp.modules.sample_loop` enters it for a whole reverse
        chain, so guidance costs one host synchronization per plan instead of one
        per denoising step (on a GPU every ``bool(tensor)`` waits for the queue)."""
        return _DeferredChecks(self)

    def report(self) -> None:
        """Warn about (and count in ``skipped``) the trajectories whose guidance was skipped so far."""
        pending, self._pending = self._pending, None
        if pending is None:
            return
        count = int(pending)
        if count:
            self.skipped += count
            warnings.warn(
                f"DADP guidance: non-finite gradient for {count} trajectories; their guidance is skipped",
                RuntimeWarning,
                stacklevel=3,
            )

    @property
    def active(self) -> bool:
        """Whether any term guides (λ with J, or a β with its energy)."""
        return self.alpha > 0 and (self.lam > 0 or self.beta_forward > 0 or self.beta_inverse > 0)

    @property
    def uses_context(self) -> bool:
        """Whether :func:`~torchrl_dadp.modules.sample_loop` must build the step's context: only
        for the options beyond Eq. 19 (the paper's guide needs μ, Σ^i and i alone)."""
        return self.target != "mean" or self.final_step != "zero" or self.n_guide_steps > 1

    def objective(
        self,
        mu: torch.Tensor,
        t: torch.Tensor,
        *,
        clean: bool = False,
        valid: torch.Tensor | None = None,
        every_energy: bool = False,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """``λJ − β_F E^F − β_I E^I`` per trajectory ``[*batch]``, with its parts (Eq. 18).

        J is read at the noise level of ``τ^{i−1}`` (step ``max(i − 1, 0)``), or at step 0 when
        ``clean`` (the objective of a predicted clean plan τ̂^0). ``valid`` (``[*batch, H − 1]``,
        optional) keeps only those transitions in the energies; ``every_energy`` adds the
        energies whose β is 0 and each energy's terms per transition (``energy_*_per_step``):
        what :class:`~torchrl_dadp.objectives.DADPGuidanceLoss` reports."""
        parts: dict[str, torch.Tensor] = {}
        total = torch.zeros(mu.shape[:-2], device=mu.device, dtype=mu.dtype)
        if self.lam > 0:
            level = torch.zeros_like(t) if clean else (t - 1).clamp_min(0)
            parts["return"] = self.return_predictor(mu, level)
            total = total + self.lam * parts["return"]
        for name, energy, beta in (
            ("forward", self.forward_energy, self.beta_forward),
            ("inverse", self.inverse_energy, self.beta_inverse),
        ):
            if energy is None or not (beta > 0 or every_energy):
                continue
            if valid is None and not every_energy:  # the sampling path
                parts[f"energy_{name}"] = energy(mu)
            else:
                per_step = energy.per_step(mu)
                if valid is not None:  # select, not multiply: a NaN on a masked step stays out
                    per_step = torch.where(valid, per_step, torch.zeros_like(per_step))
                w = energy.weights(mu)
                parts[f"energy_{name}"] = (per_step if w is None else per_step * w).sum(-1)
                parts[f"energy_{name}_per_step"] = per_step
            total = total - beta * parts[f"energy_{name}"]
        return total, parts

    def _total(self, mu: torch.Tensor, t: torch.Tensor, clean: bool = False) -> torch.Tensor:
        return self.objective(mu, t, clean=clean)[0].sum()

    def gradient(self, mu: torch.Tensor, t: torch.Tensor, *, clean: bool = False) -> torch.Tensor:
        """``g = ∇_μ(λJ − βE)`` (Eq. 18); μ is detached, so nothing flows into the denoiser."""
        if self.compile_options is not None:
            if self._compiled_grad is None:
                self._compiled_grad = torch.compile(
                    torch.func.grad(self._total), **{"dynamic": False, **self.compile_options}
                )
            with torch.enable_grad():
                grad = self._compiled_grad(mu.detach(), t, clean)
        else:
            with torch.enable_grad():
                mu = mu.detach().requires_grad_(True)
                (grad,) = torch.autograd.grad(self._total(mu, t, clean), mu)
        return self._finite(grad)

    def gradient_through_denoiser(
        self, x: torch.Tensor, t: torch.Tensor, predict_x0
    ) -> torch.Tensor:
        """``∇_{τ^i}(λJ − βE)(τ̂^0(τ^i))``: the objective of the predicted clean plan,
        differentiated through the denoiser (diffusion posterior sampling)."""
        with torch.enable_grad():
            x = x.detach().requires_grad_(True)
            (grad,) = torch.autograd.grad(self._total(predict_x0(x), t, True), x)
        return self._finite(grad)

    def _finite(self, grad: torch.Tensor) -> torch.Tensor:
        finite = torch.isfinite(grad).flatten(-2).all(-1)
        grad = torch.where(finite[..., None, None], grad, torch.zeros_like(grad))
        bad = (~finite).sum()
        self._pending = bad if self._pending is None else self._pending + bad
        if not self._deferred:
            self.report()
        return grad

    def step_size(self, variance: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The factor of g at step i: αΣ^i (``"paper"``, Eq. 19), gated or bounded."""
        if self.schedule == "bounded":
            variance = variance.clamp_max(self.max_variance)
        elif self.schedule == "gated":
            gate = (t < self.gate_steps).to(variance.dtype)
            variance = variance * gate.reshape(*t.shape, *([1] * (variance.ndim - t.ndim)))
        return self.alpha * variance

    def forward(
        self,
        mean: torch.Tensor,
        variance: torch.Tensor,
        t: torch.Tensor,
        context: StepContext | None = None,
    ) -> torch.Tensor:
        """The guided mean ``μ + αΣ^i g`` (Eq. 19); ``mean`` itself when the guide is inactive.

        With ``context`` (``torchrl_dadp.modules.diffusion.StepContext``, passed by
        :func:`~torchrl_dadp.modules.sample_loop`) the options of the constructor apply."""
        if not self.active:
            return mean
        if context is None and (self.target != "mean" or self.final_step != "zero"):
            raise ValueError(
                f"DADPGuide(target={self.target!r}, final_step={self.final_step!r}) needs the "
                "step's context (call it through sample_loop)"
            )
        if context is not None and context.final and self.final_step == "clipped":
            variance = context.final_variance
        if self.schedule == "gated" and int(t.reshape(-1).min()) >= self.gate_steps:
            return mean  # not yet in the guided steps: no gradient to compute
        step = self.step_size(variance, t)
        project = context.project if context is not None else (lambda v: v)
        guided = mean
        for _ in range(self.n_guide_steps):
            shift = guided - mean
            if self.target == "mean":
                grad = self.gradient(guided, t)
            elif self.target == "x0":
                grad = self.gradient(context.x0 + shift, t, clean=True)
            else:
                grad = self.gradient_through_denoiser(context.x + shift, t, context.predict_x0)
            delta = step * grad
            if self.max_shift is not None:  # a no-op on every entry within the bound
                delta = delta.clamp(-self.max_shift, self.max_shift)
            guided = project(guided + delta)
        return guided


class _DeferredChecks:
    def __init__(self, guide: DADPGuide):
        self.guide = guide

    def __enter__(self) -> DADPGuide:
        self.previous, self.guide._deferred = self.guide._deferred, True
        return self.guide

    def __exit__(self, *exc) -> None:
        self.guide._deferred = self.previous
        if not self.previous:
            self.guide.report()


class DiffuserValueGuide(nn.Module):
    """Diffuser's original value guidance (``n_step_guided_p_sample``), for comparison with DADP.

    Before each denoising step, ``n_guide_steps`` times: ``g = ∇_{τ^i} J(τ^i, i)``,
    scaled by the posterior variance of step i (Diffuser's fix 3d7361c: variance,
    not std) when ``scale_grad_by_std``, zeroed for ``i < t_stopgrad``, then
    ``τ^i ← τ^i + scale·g`` and the constraints re-imposed. Unlike DADP, the
    gradient is taken at the noisy sample τ^i, not at the denoised mean.
    Used as ``sample_loop(..., pre_guide=DiffuserValueGuide(...))``.

    Keyword Args:
        scale (float): Defaults to ``0.1`` (Diffuser's locomotion config).
        n_guide_steps (int): Defaults to ``2``.
        t_stopgrad (int): Defaults to ``2``.
        scale_grad_by_std (bool): Defaults to ``True``.
    """

    def __init__(
        self,
        return_predictor: ReturnPredictor,
        process,
        *,
        scale: float = 0.1,
        n_guide_steps: int = 2,
        t_stopgrad: int = 2,
        scale_grad_by_std: bool = True,
    ):
        super().__init__()
        if scale < 0 or n_guide_steps < 0:
            raise ValueError(
                f"scale and n_guide_steps must be non-negative, got {scale}, {n_guide_steps}"
            )
        self.return_predictor = return_predictor
        self.process = process
        self.scale, self.n_guide_steps, self.t_stopgrad = scale, n_guide_steps, t_stopgrad
        self.scale_grad_by_std = scale_grad_by_std

    def forward(self, x: torch.Tensor, t: torch.Tensor, project=lambda v: v) -> torch.Tensor:
        from torchrl_dadp.modules.diffusion.process import extract

        for _ in range(self.n_guide_steps):
            with torch.enable_grad():
                xg = x.detach().requires_grad_(True)
                (grad,) = torch.autograd.grad(self.return_predictor(xg, t).sum(), xg)
            if self.scale_grad_by_std:
                grad = extract(self.process.posterior_variance, t, x.shape) * grad
            grad = torch.where(
                (t < self.t_stopgrad).reshape(*t.shape, 1, 1), torch.zeros_like(grad), grad
            )
            x = project(x.detach() + self.scale * grad)
        return x


VARIANTS = ("diffuser", "dadp-f", "dadp-i", "dadp-fi", "diffuser-value")


def make_guide(
    variant: str,
    *,
    return_predictor: ReturnPredictor | None = None,
    forward_energy: DynamicsEnergy | None = None,
    inverse_energy: DynamicsEnergy | None = None,
    process=None,
    alpha: float = PLANNER.alpha,
    lam: float = PLANNER.lam,
    beta: float = PLANNER.beta,
    beta_forward: float | None = None,
    beta_inverse: float | None = None,
    compile: bool | dict = PLANNER.compile,
    guide_options: dict | None = None,
    **diffuser_kwargs,
) -> tuple[DADPGuide | None, DiffuserValueGuide | None]:
    """``(guide, pre_guide)`` for :func:`~torchrl_dadp.modules.sample_loop`, by variant name.

    * ``"diffuser"``: λJ on μ, β = 0 (the paper's "w/o alignment" ablation; λ = 0 is unguided Diffuser).
    * ``"dadp-f"`` / ``"dadp-i"``: λJ − βE^F / λJ − βE^I (Eq. 18).
    * ``"dadp-fi"``: λJ − β_F E^F − β_I E^I (``beta_forward``, ``beta_inverse`` default to ``beta``).
    * ``"diffuser-value"``: Diffuser's original rule (:class:`DiffuserValueGuide`); needs ``process``.

    J is optional for the DADP variants (λ is then 0, e.g. Maze2D with goal inpainting only).
    ``compile`` and ``guide_options`` (``schedule``, ``gate_steps``, ``max_variance``, ``target``,
    ``n_guide_steps``, ``final_step``, ``max_shift``) are :class:`DADPGuide`'s (the DADP variants).
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; expected one of {list(VARIANTS)}")
    lam = lam if return_predictor is not None else 0.0
    if variant == "diffuser-value":
        if return_predictor is None or process is None:
            raise ValueError(
                "variant 'diffuser-value' needs a return_predictor and the diffusion process"
            )
        return None, DiffuserValueGuide(return_predictor, process, **diffuser_kwargs)
    forward_weight = (
        (beta if beta_forward is None else beta_forward)
        if variant in ("dadp-f", "dadp-fi")
        else 0.0
    )
    inverse_weight = (
        (beta if beta_inverse is None else beta_inverse)
        if variant in ("dadp-i", "dadp-fi")
        else 0.0
    )
    guide = DADPGuide(
        return_predictor=return_predictor,
        forward_energy=forward_energy if forward_weight > 0 else None,
        inverse_energy=inverse_energy if inverse_weight > 0 else None,
        alpha=alpha,
        lam=lam,
        beta_forward=forward_weight,
        beta_inverse=inverse_weight,
        compile=compile,
        **(guide_options or {}),
    )
    return guide, None


def energy_curvature(
    energy: nn.Module, x: torch.Tensor, *, iterations: int = 20, generator=None
) -> torch.Tensor:
    """The largest eigenvalue of the Hessian of ``energy`` at each plan ``x [*batch, H, D]``.

    Power iteration on Hessian-vector products (double backward), ``[*batch]``. E is a sum of
    squared residuals, so near a consistent plan its Hessian is positive semi-definite and the
    largest eigenvalue is the curvature along E's stiffest direction.

    Examples:
        >>> from torchrl_dadp.modules import ForwardDynamicsVAE, TransitionLayout
        >>> layout = TransitionLayout(1, 1)
        >>> class Quadratic(nn.Module):  # E(x) = 3 Σ x², Hessian 6·I
        ...     def forward(self, x):
        ...         return 3 * x.pow(2).sum((-2, -1))
        >>> round(float(energy_curvature(Quadratic(), torch.randn(2, 4, 2))[0]), 4)
        6.0
    """
    x = x.detach()
    v = torch.randn(x.shape, generator=generator, dtype=x.dtype).to(x.device)
    v = v / v.flatten(-2).norm(dim=-1)[..., None, None]
    eig = torch.zeros(x.shape[:-2], dtype=x.dtype, device=x.device)
    with torch.enable_grad():
        xr = x.requires_grad_(True)
        (grad,) = torch.autograd.grad(energy(xr).sum(), xr, create_graph=True)
        for _ in range(iterations):
            (hv,) = torch.autograd.grad(grad, xr, grad_outputs=v, retain_graph=True)
            eig = (hv * v).flatten(-2).sum(-1)
            v = hv / hv.flatten(-2).norm(dim=-1).clamp_min(1e-30)[..., None, None]
    return eig.detach()


def stable_max_variance(
    energy: nn.Module, x: torch.Tensor, *, beta: float, alpha: float = 1.0, **kwargs
) -> float:
    """The ``"bounded"`` schedule's rule: the largest Σ for which ``αΣβ∇E`` does not overshoot.

    A gradient step of size η on β·E multiplies the error along an eigendirection of curvature
    κ by ``1 − ηβκ``: it converges without oscillating for ``ηβκ ≤ 1`` and diverges past 2. With
    η = αΣ and κ the largest curvature over the plans ``x`` (:func:`energy_curvature`), the
    bound is ``1 / (αβκ)``. Measure it on plans of the trained planner (docs/alignment.md).
    """
    if beta <= 0 or alpha <= 0:
        raise ValueError(f"beta and alpha must be positive, got {beta}, {alpha}")
    kappa = float(energy_curvature(energy, x, **kwargs).max())
    return 1.0 / (alpha * beta * max(kappa, 1e-12))
