"""Dynamics feasibility beyond the paper's guided mean: in the loop, after it, and in the ranking.

The paper aligns a plan only through the guided mean of Eq. 19, which moves the plans'
simulator inconsistency by a few percent (docs/alignment.md). These objects act on the
*predicted clean plan* and the *finished plan* instead, in the normalized space the
diffusion model and the VAEs share; each is an option of the planner, off by default:

* :class:`ModelRollout` (``x0_hook`` of :func:`~torchrl_dadp.modules.sample_loop`): at the
  last diffusion steps, the states of τ̂^0 are replaced by a rollout through the forward model
  M_f from s_0, of the plan's own actions (``mode="actions"``, as model-based diffusion
  planners do) or of the actions the inverse model M_i gives to follow the planned states
  (``mode="track"``); denoising then continues with s_0 and the goal inpainted.
* :class:`ConsistencyProjection` (``refine``): gradient steps of ``β_F E^F + β_I E^I`` (Eqs.
  16–17) on the finished τ^0 with s_0 and the goal re-imposed, plus a proximity term
  ``ρ‖τ − τ_denoiser‖²`` that keeps the denoiser's path.
* :class:`RolloutRanker`: ranks K candidate plans by a rollout of their own actions through
  M_f from s_0 (distance of the rollout's end to the goal, and E^F of the plan).
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from torchrl_dadp.modules.defaults import PLANNER
from torchrl_dadp.modules.layout import TransitionLayout
from torchrl_dadp.modules.models.dynamics_vae import ForwardDynamicsVAE, InverseDynamicsVAE

__all__ = ["ModelRollout", "ConsistencyProjection", "RolloutRanker", "model_rollout"]


def model_rollout(
    forward_vae: ForwardDynamicsVAE,
    layout: TransitionLayout,
    plans: torch.Tensor,
    *,
    inverse_vae: InverseDynamicsVAE | None = None,
    action_low: torch.Tensor | float | None = None,
    action_high: torch.Tensor | float | None = None,
) -> torch.Tensor:
    """The plans ``[*batch, H, D]`` rolled out through M_f from their s_0 (normalized units).

    Without ``inverse_vae`` the plan's own actions are executed: ``ŝ_{t+1} = M_f(ŝ_t, a_t)``.
    With it, each action is the one M_i gives to reach the planned next state from the rolled-out
    one, ``a_t = M_i(ŝ_t, s_{t+1})`` (Decision Diffuser's execution, inside the model). Actions
    are clamped to ``[action_low, action_high]`` when given. The last action is kept. The result
    is consistent under M_f by construction: E^F is 0 up to the float error.
    """
    obs, act = layout.unpack(plans)
    state = obs[..., 0, :]
    states, actions = [state], []
    for h in range(obs.shape[-2] - 1):
        a = (
            act[..., h, :]
            if inverse_vae is None
            else inverse_vae.predict(state, obs[..., h + 1, :])
        )
        if action_low is not None or action_high is not None:
            a = a.clamp(action_low, action_high)
        state = forward_vae.predict(state, a)
        states.append(state)
        actions.append(a)
    actions.append(act[..., -1, :])
    return layout.pack(torch.stack(states, -2), torch.stack(actions, -2))


class ModelRollout(nn.Module):
    """Feasibility inside the reverse loop: τ̂^0 moved onto a rollout through the forward model.

    Used as ``sample_loop(..., x0_hook=ModelRollout(...))``: at every diffusion step ``i <
    steps`` the predicted clean plan becomes ``(1 − mix)·τ̂^0 + mix·rollout(τ̂^0)``
    (:func:`model_rollout`), the step's mean is formed from it, and the constraints (s_0, the
    goal) are re-imposed, so denoising continues from a plan the learned dynamics can produce.

    Args:
        forward_vae (ForwardDynamicsVAE): M_f.
        layout (TransitionLayout): how plans are packed.

    Keyword Args:
        inverse_vae (InverseDynamicsVAE, optional): needed by ``mode="track"``.
        mode (str): ``"actions"`` (the plan's own actions are rolled out) or ``"track"`` (the
            actions M_i gives to follow the planned states). Defaults to ``"actions"``.
        steps (int): act at the diffusion steps ``i < steps``. Defaults to ``1`` (the last).
        mix (float): how far τ̂^0 moves to the rollout, in (0, 1]. Defaults to ``1`` (replaced).
        action_low, action_high: action bounds in normalized units (the clamp of the rollout).

    Examples:
        >>> layout = TransitionLayout(4, 2)
        >>> hook = ModelRollout(ForwardDynamicsVAE(4, 2), layout, steps=2)
        >>> x0 = torch.randn(3, 8, 6)
        >>> bool((hook(x0, torch.full((3,), 5)) == x0).all()), bool((hook(x0, torch.full((3,), 1)) != x0).any())
        (True, True)
    """

    def __init__(
        self,
        forward_vae: ForwardDynamicsVAE,
        layout: TransitionLayout,
        *,
        inverse_vae: InverseDynamicsVAE | None = None,
        mode: Literal["actions", "track"] = "actions",
        steps: int = PLANNER.rollout_steps,
        mix: float = PLANNER.rollout_mix,
        action_low: torch.Tensor | float | None = None,
        action_high: torch.Tensor | float | None = None,
    ):
        super().__init__()
        if mode not in ("actions", "track"):
            raise ValueError(f"mode must be 'actions' or 'track', got {mode!r}")
        if mode == "track" and inverse_vae is None:
            raise ValueError("mode='track' needs the inverse_vae (M_i gives the tracking actions)")
        if not (isinstance(steps, int) and steps >= 1):
            raise ValueError(f"steps must be an int >= 1, got {steps!r}")
        if not 0 < mix <= 1:
            raise ValueError(f"mix must be in (0, 1], got {mix!r}")
        layout.check_vae(forward_vae, kind="forward", name="forward_vae")
        if inverse_vae is not None:
            layout.check_vae(inverse_vae, kind="inverse", name="inverse_vae")
        self.forward_vae, self.inverse_vae, self.layout = forward_vae, inverse_vae, layout
        self.mode, self.steps, self.mix = mode, steps, float(mix)
        # buffers, so that the bounds follow the planner to its device
        for name, value in (("action_low", action_low), ("action_high", action_high)):
            self.register_buffer(
                name, None if value is None else torch.as_tensor(value, dtype=torch.float32)
            )

    def forward(self, x0: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if int(t.reshape(-1).min()) >= self.steps:
            return x0
        with torch.no_grad():
            rolled = model_rollout(
                self.forward_vae,
                self.layout,
                x0,
                inverse_vae=self.inverse_vae if self.mode == "track" else None,
                action_low=self.action_low,
                action_high=self.action_high,
            )
        active = (t < self.steps).to(x0.dtype).reshape(*t.shape, 1, 1)
        return x0 + self.mix * active * (rolled - x0)


class ConsistencyProjection(nn.Module):
    """A final consistency projection of the finished plan (``refine`` of ``sample_loop``).

    ``steps`` gradient steps of ``β_F E^F(τ) + β_I E^I(τ) + ρ‖τ − τ_0‖²`` (Eqs. 16–17 plus a
    proximity term to the denoiser's plan τ_0) with step size ``lr``, the constraints (s_0, the
    goal) re-imposed after each. ``frozen`` entries of the transition (e.g. the planned
    positions) are held. A plan whose projection turns non-finite keeps the denoiser's.
    Stability: the step is stable while ``lr·(β κ + 2ρ) < 2`` for E's curvature κ
    (:func:`~torchrl_dadp.modules.energy_curvature`).

    Keyword Args:
        forward_energy, inverse_energy (DynamicsEnergy, optional): E^F, E^I (at least one).
        beta_forward, beta_inverse (float): their weights. Default to ``1`` and ``0``.
        steps (int): gradient steps. Defaults to ``20``.
        lr (float): step size. Defaults to ``0.05``.
        proximity (float): ρ. Defaults to ``0`` (no proximity term).
        frozen (torch.Tensor, optional): ``[transition_dim]`` bool mask of held entries.

    Examples:
        >>> from torchrl_dadp.modules import DynamicsEnergy, ForwardDynamicsVAE, TransitionLayout
        >>> layout = TransitionLayout(4, 2)
        >>> energy = DynamicsEnergy(ForwardDynamicsVAE(4, 2), layout)
        >>> refine = ConsistencyProjection(forward_energy=energy, steps=10, lr=0.05)
        >>> x = torch.randn(3, 8, 6)
        >>> bool((energy(refine(x)) < energy(x)).all())
        True
    """

    def __init__(
        self,
        *,
        forward_energy: nn.Module | None = None,
        inverse_energy: nn.Module | None = None,
        beta_forward: float = PLANNER.projection_beta,
        beta_inverse: float = 0.0,
        steps: int = 20,
        lr: float = PLANNER.projection_lr,
        proximity: float = PLANNER.projection_proximity,
        frozen: torch.Tensor | None = None,
    ):
        super().__init__()
        terms = [
            (e, b)
            for e, b in ((forward_energy, beta_forward), (inverse_energy, beta_inverse))
            if e is not None and b > 0
        ]
        if not terms:
            raise ValueError(
                "ConsistencyProjection needs an energy with a positive weight (beta_forward or beta_inverse)"
            )
        for name, value in (
            ("beta_forward", beta_forward),
            ("beta_inverse", beta_inverse),
            ("lr", lr),
            ("proximity", proximity),
        ):
            if not (isinstance(value, (int, float)) and 0 <= value < float("inf")):
                raise ValueError(f"{name} must be a finite non-negative number, got {value!r}")
        if not (isinstance(steps, int) and steps >= 1) or lr <= 0:
            raise ValueError(f"steps must be an int >= 1 and lr positive, got {steps!r}, {lr!r}")
        self.forward_energy, self.inverse_energy = forward_energy, inverse_energy
        self.beta_forward, self.beta_inverse = float(beta_forward), float(beta_inverse)
        self.steps, self.lr, self.proximity = steps, float(lr), float(proximity)
        self.register_buffer(
            "frozen", None if frozen is None else torch.as_tensor(frozen, dtype=torch.bool)
        )

    def objective(self, x: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """``β_F E^F + β_I E^I + ρ‖x − reference‖²`` per plan ``[*batch]``."""
        total = self.proximity * (x - reference).pow(2).sum((-2, -1))
        if self.forward_energy is not None and self.beta_forward > 0:
            total = total + self.beta_forward * self.forward_energy(x)
        if self.inverse_energy is not None and self.beta_inverse > 0:
            total = total + self.beta_inverse * self.inverse_energy(x)
        return total

    def forward(self, x: torch.Tensor, project=lambda v: v) -> torch.Tensor:
        reference = x.detach()
        y = reference
        for _ in range(self.steps):
            with torch.enable_grad():
                yr = y.detach().requires_grad_(True)
                (grad,) = torch.autograd.grad(self.objective(yr, reference).sum(), yr)
            if self.frozen is not None:
                grad = grad.masked_fill(self.frozen.to(grad.device), 0.0)
            y = project(y - self.lr * grad)
        finite = torch.isfinite(y).flatten(-2).all(-1)[..., None, None]
        return torch.where(finite, y, reference)


class RolloutRanker(nn.Module):
    """Ranks candidate plans by a rollout of their own actions through M_f from s_0.

    ``score = −(goal_weight·‖ŝ_T − g‖² + energy_weight·E^F(τ))`` per candidate, ŝ_T the end
    of the rollout (:func:`model_rollout`) compared with the goal on its first ``goal_dims``
    entries (normalized units); without a goal only the inconsistency counts.

    Examples:
        >>> layout = TransitionLayout(4, 2)
        >>> ranker = RolloutRanker(ForwardDynamicsVAE(4, 2), layout)
        >>> ranker(torch.randn(2, 5, 8, 6), goal=torch.zeros(2, 4), goal_dims=2).shape
        torch.Size([2, 5])
    """

    def __init__(
        self,
        forward_vae: ForwardDynamicsVAE,
        layout: TransitionLayout,
        *,
        goal_weight: float = 1.0,
        energy_weight: float = 1.0,
    ):
        super().__init__()
        layout.check_vae(forward_vae, kind="forward", name="forward_vae")
        if goal_weight < 0 or energy_weight < 0 or goal_weight + energy_weight == 0:
            raise ValueError(
                f"goal_weight and energy_weight must be non-negative, not both 0; got {goal_weight}, {energy_weight}"
            )
        self.forward_vae, self.layout = forward_vae, layout
        self.goal_weight, self.energy_weight = float(goal_weight), float(energy_weight)

    @torch.no_grad()
    def forward(
        self, plans: torch.Tensor, goal: torch.Tensor | None = None, goal_dims: int | None = None
    ) -> torch.Tensor:
        """``plans [n, K, H, D]`` (normalized), ``goal [n, obs_dim]`` → scores ``[n, K]`` (higher is better)."""
        obs, act = self.layout.unpack(plans)
        predicted = self.forward_vae.predict(obs[..., :-1, :], act[..., :-1, :])
        score = -self.energy_weight * (predicted - obs[..., 1:, :]).pow(2).sum((-2, -1))
        if goal is not None and self.goal_weight > 0:
            end = model_rollout(self.forward_vae, self.layout, plans)[..., -1, :]
            obs_end = self.layout.unpack(end)[0]
            dims = obs_end.shape[-1] if goal_dims is None else goal_dims
            gap = (obs_end[..., :dims] - goal[:, None, :dims]).pow(2).sum(-1)
            score = score - self.goal_weight * gap
        return score
