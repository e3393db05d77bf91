"""From settings to a planner: :func:`make_planner`, the one factory of a
:class:`~torchrl_dadp.modules.DADPPlanner` from a :class:`~torchrl_dadp.modules.PlannerSpec`
and the trained parts (the guide of the variant, Eqs. 18–20, the alignment options beside it,
the proposal, the action rule)."""

from __future__ import annotations

import torch

from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion
from torchrl_dadp.modules.feasibility import ConsistencyProjection, ModelRollout, RolloutRanker
from torchrl_dadp.modules.guidance import DynamicsEnergy, make_guide
from torchrl_dadp.modules.planner.action_rules import make_action_rule
from torchrl_dadp.modules.planner.policy import DADPPlanner
from torchrl_dadp.modules.planner.proposal import PlanProposal
from torchrl_dadp.modules.planner.spec import PlannerSpec
from torchrl_dadp.normalization import as_normalization

__all__ = ["make_planner"]


def make_planner(
    spec: PlannerSpec,
    variant: str,
    diffusion_model: TrajectoryDiffusion,
    normalization=None,
    *,
    return_predictor=None,
    vaes: dict | None = None,
    action_spec=None,
    **keys,
) -> DADPPlanner:
    """The planner of ``variant`` (``"diffuser"``, ``"dadp-f"``, ...) with the settings ``spec``
    over the trained parts: its :class:`~torchrl_dadp.modules.PlanProposal`, its action rule
    and the :class:`~torchrl_dadp.modules.DADPPlanner` that executes them (Algorithm 1).

    ``normalization``: the :class:`~torchrl_dadp.normalization.Normalization` the parts were
    trained with (or a ``{field: normalizer}`` mapping); ``vaes``: ``{"forward": ...,
    "inverse": ...}`` (the variants that need one); ``return_predictor`` ranks candidates
    (without it, or a rollout ranker, one plan is sampled)."""
    layout = diffusion_model.layout
    normalization = as_normalization(normalization)
    dtype = None if spec.energy_dtype is None else getattr(torch, spec.energy_dtype)
    energies = {k: DynamicsEnergy(v, layout, dtype=dtype) for k, v in (vaes or {}).items()}
    options = _alignment(spec, variant, layout, vaes or {}, energies, normalization, action_spec)
    guide, pre_guide = make_guide(
        variant,
        return_predictor=return_predictor,
        forward_energy=energies.get("forward"),
        inverse_energy=energies.get("inverse"),
        process=diffusion_model.process,
        alpha=spec.alpha,
        lam=spec.lam,
        beta=spec.beta,
        beta_forward=spec.beta_forward,
        beta_inverse=spec.beta_inverse,
        compile=spec.compile,
        guide_options=options["guide"],
    )
    if spec.action_mode == "inverse" and "inverse" not in (vaes or {}):
        raise ValueError(
            "action_mode='inverse' needs the run's inverse dynamics VAE (vaes['inverse'])"
        )
    proposal = PlanProposal(
        diffusion_model,
        horizon=spec.horizon,
        guide=guide,
        pre_guide=pre_guide,
        return_predictor=return_predictor,
        ranker=options["ranker"],
        num_candidates=spec.num_candidates,
        x0_hook=options["x0_hook"],
        refine=options["refine"],
        warm_start=spec.warm_start,
        sampler=spec.sampler,
        num_sample_steps=spec.num_sample_steps,
        eta=spec.eta,
        seed=spec.seed,
        normalization=normalization,
        goal_speed=spec.goal_speed,
        goal_hold=spec.goal_hold,
        goal_arrival=spec.goal_arrival,
    )
    rule = make_action_rule(
        spec.action_mode,
        layout,
        follow_gains=spec.follow_gains,
        lookahead=spec.lookahead,
        inverse_vae=(vaes or {}).get("inverse") if spec.action_mode == "inverse" else None,
        inverse_index=spec.inverse_index,
        normalization=normalization,
    )
    return DADPPlanner(
        proposal,
        action_mode=rule,
        replan_every=spec.replan_every,
        goal_key=spec.goal_key,
        action_spec=action_spec,
        **keys,  # observation_key, action_key, plan_key
    )


def _alignment(spec, variant, layout, vaes, energies, normalization, action_spec) -> dict:
    """The guide options and feasibility objects of the alignment settings; all ``None`` for
    ``"diffuser"`` / ``"diffuser-value"``, which stay the paper's ablation."""

    def need(kind, what):
        if kind not in vaes:
            raise ValueError(f"{what} needs the run's {kind} dynamics VAE")
        return vaes[kind]

    guide = {
        "schedule": spec.schedule,
        "gate_steps": spec.gate_steps,
        "max_variance": spec.max_variance,
        "target": spec.guide_target,
        "n_guide_steps": spec.n_guide_steps,
        "final_step": spec.final_step,
        "max_shift": spec.max_shift,
    }
    out = {"guide": None, "x0_hook": None, "refine": None, "ranker": None}
    if variant in ("diffuser", "diffuser-value"):
        return out
    out["guide"] = guide
    low, high = _normalized_action_bounds(layout, normalization, action_spec)
    if spec.rollout is not None:
        out["x0_hook"] = ModelRollout(
            need("forward", f"rollout={spec.rollout!r}"),
            layout,
            inverse_vae=need("inverse", "rollout='track'") if spec.rollout == "track" else None,
            mode=spec.rollout,
            steps=spec.rollout_steps,
            mix=spec.rollout_mix,
            action_low=low,
            action_high=high,
        )
    if spec.projection_steps > 0:
        kinds = {
            "dadp-f": ("forward",),
            "dadp-i": ("inverse",),
            "dadp-fi": ("forward", "inverse"),
        }[variant]
        frozen = None
        if spec.projection_hold == "positions":
            frozen = torch.zeros(layout.transition_dim, dtype=torch.bool)
            start = layout.observation_slice.start
            frozen[start : start + layout.action_dim] = True
        for kind in kinds:
            need(kind, f"projection of {variant}")
        out["refine"] = ConsistencyProjection(
            forward_energy=energies.get("forward") if "forward" in kinds else None,
            inverse_energy=energies.get("inverse") if "inverse" in kinds else None,
            beta_forward=spec.projection_beta if "forward" in kinds else 0.0,
            beta_inverse=spec.projection_beta if "inverse" in kinds else 0.0,
            steps=spec.projection_steps,
            lr=spec.projection_lr,
            proximity=spec.projection_proximity,
            frozen=frozen,
        )
    if spec.ranking == "rollout":
        out["ranker"] = RolloutRanker(need("forward", "ranking='rollout'"), layout)
    return out


def _normalized_action_bounds(layout, normalization, action_spec):
    """The env's action bounds (``[-1, 1]`` without a spec) in the planner's normalized units."""
    if action_spec is not None:
        low, high = action_spec.space.low, action_spec.space.high
    else:
        low, high = -1.0, 1.0
    low = torch.as_tensor(low, dtype=torch.float32).expand(layout.action_dim).clone()
    high = torch.as_tensor(high, dtype=torch.float32).expand(layout.action_dim).clone()
    low, high = normalization.normalize("action", low), normalization.normalize("action", high)
    return torch.minimum(low, high), torch.maximum(low, high)
