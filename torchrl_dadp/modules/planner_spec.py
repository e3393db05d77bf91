"""The planner's settings: everything besides the trained networks that makes a planner.

:class:`PlannerSpec` is the one list of planner settings and their defaults: the DADP app builds
it from its config (:meth:`PlannerSpec.from_config`) and writes it next to its checkpoints
(``checkpoints/planner.json``); :func:`torchrl_dadp.load_planner` reads it back and
:meth:`PlannerSpec.build` makes the :class:`~torchrl_dadp.modules.DADPPlanner` of a variant.
"""

from __future__ import annotations

import dataclasses

import torch

from torchrl_dadp._checks import is_count, is_finite_non_negative
from torchrl_dadp.modules.action_rules import make_action_rule
from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion
from torchrl_dadp.modules.planner import DADPPlanner
from torchrl_dadp.modules.proposal import PlanProposal
from torchrl_dadp.normalization import as_normalization

__all__ = ["PlannerSpec"]


@dataclasses.dataclass
class PlannerSpec:
    """Everything besides the trained networks that makes a :class:`DADPPlanner`: a run's planner.

    The DADP app writes it next to its checkpoints (``checkpoints/planner.json``);
    :func:`torchrl_dadp.load_planner` reads it back, so the planner it returns is the one the
    app evaluated. Guidance: ``alpha`` (α), ``lam`` (λ), ``beta`` (β, or ``beta_forward`` /
    ``beta_inverse`` per variant), Eq. 18–19.

    Alignment options beyond Eq. 19, used by the aligned variants only (``"diffuser"`` stays the
    paper's ablation, with the same sampler and action rule): the guide's ``schedule``,
    ``gate_steps``, ``max_variance``, ``guide_target`` (its ``target``), ``n_guide_steps``,
    ``final_step`` and ``max_shift`` (:class:`~torchrl_dadp.modules.DADPGuide`); ``rollout`` (``"actions"`` or
    ``"track"``) with ``rollout_steps`` / ``rollout_mix`` (:class:`~torchrl_dadp.modules.ModelRollout`);
    ``projection_steps`` > 0 with ``projection_lr``, ``projection_beta`` (the weight of the
    variant's E), ``projection_proximity`` and ``projection_hold`` (``"positions"``: the planned
    positions held) (:class:`~torchrl_dadp.modules.ConsistencyProjection`); ``ranking``
    (``"return"``: J; ``"rollout"``: :class:`~torchrl_dadp.modules.RolloutRanker`).

    Goal-aware replanning (every variant, ``"diffuser"`` included: it is execution, not
    alignment): ``goal_speed``, ``goal_arrival`` and ``goal_hold`` (:class:`~torchrl_dadp.modules.PlanProposal`),
    for the ``"plan"`` and ``"inverse"`` rules that execute the plan near the goal.

    Examples:
        >>> spec = PlannerSpec(horizon=128, action_mode="follow", replan_every=32)
        >>> PlannerSpec.from_dict(spec.to_dict()) == spec
        True
        >>> PlannerSpec.from_dict({"horizon": 8, "depth": 3})
        Traceback (most recent call last):
        ...
        ValueError: planner settings: unknown entries ['depth']; expected names from ...
    """

    horizon: int
    goal_key: str | None = None
    num_candidates: int = 1
    replan_every: int | None = 1
    action_mode: str = "plan"
    follow_gains: tuple[float, float] = (10.0, 1.0)
    lookahead: float = 0.25
    warm_start: int | None = None
    sampler: str = "ddpm"
    num_sample_steps: int | None = None
    eta: float = 0.0
    seed: int = 0
    alpha: float = 1.0
    lam: float = 0.0
    beta: float = 0.1
    beta_forward: float | None = None
    beta_inverse: float | None = None
    energy_dtype: str | None = None
    compile: bool = False
    # alignment options beyond Eq. 19 (docs/alignment.md); the defaults are the paper's planner
    schedule: str = "paper"
    gate_steps: int | None = None
    max_variance: float | None = None
    guide_target: str = "mean"
    n_guide_steps: int = 1
    final_step: str = "zero"
    max_shift: float | None = None
    rollout: str | None = None
    rollout_steps: int = 1
    rollout_mix: float = 1.0
    projection_steps: int = 0
    projection_lr: float = 0.05
    projection_beta: float = 1.0
    projection_proximity: float = 0.0
    projection_hold: str | None = None
    ranking: str = "return"
    inverse_index: str = "step"
    goal_speed: float | None = None
    goal_hold: float | None = None
    goal_arrival: float | None = None

    def __post_init__(self) -> None:
        """Refuse counts and weights that would fail, or plan nonsense, only once planning."""
        for name in ("horizon", "num_candidates"):
            if not is_count(getattr(self, name)):
                raise ValueError(f"{name}={getattr(self, name)!r}: expected an integer >= 1")
        if self.replan_every is not None and not is_count(self.replan_every):
            raise ValueError(
                f"replan_every={self.replan_every!r}: expected an integer >= 1, or None (plan once)"
            )
        for name in ("alpha", "lam", "beta", "beta_forward", "beta_inverse"):
            value = getattr(self, name)
            if not (value is None and name.startswith("beta_")) and not is_finite_non_negative(
                value
            ):
                raise ValueError(f"{name}={value!r}: expected a finite non-negative number")

    @classmethod
    def from_config(cls, cfg) -> PlannerSpec:
        """The planner of a DADP app config (``examples/dadp/config.yaml``): ``data.horizon``,
        ``env.kind`` (Maze2D plans to ``desired_goal``), ``planner.*``, ``guidance.*``,
        ``eval.seed`` and the ``alignment:`` options under their own names (an unknown name
        fails with the list of known ones). Works on an OmegaConf config or nested dicts."""
        g, p = _section(cfg, "guidance"), _section(cfg, "planner")
        spec = cls(
            horizon=_section(cfg, "data")["horizon"],
            goal_key="desired_goal" if _section(cfg, "env")["kind"] == "maze2d" else None,
            num_candidates=p["num_candidates"],
            replan_every=p["replan_every"],
            action_mode=p["action_mode"],
            follow_gains=tuple(p["follow_gains"]),
            lookahead=p["lookahead"],
            warm_start=p["warm_start"],
            inverse_index=p.get("inverse_index", "step"),
            goal_speed=p.get("goal_speed"),
            goal_hold=p.get("goal_hold"),
            goal_arrival=p.get("goal_arrival"),
            sampler=p["sampler"],
            num_sample_steps=p["num_sample_steps"],
            seed=_eval_seed(cfg),
            alpha=g["alpha"],
            lam=g["lam"],
            beta=g["beta"],
            beta_forward=g["beta_forward"],
            beta_inverse=g["beta_inverse"],
            energy_dtype=g.get("energy_dtype"),
            compile=bool(g.get("compile", False)),
        )
        alignment = cfg.get("alignment")
        return spec if alignment is None else spec.replace(**_section(cfg, "alignment"))

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["follow_gains"] = list(self.follow_gains)
        return out

    @classmethod
    def from_dict(cls, entries: dict) -> PlannerSpec:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(entries) - names)
        if unknown:
            raise ValueError(
                f"planner settings: unknown entries {unknown}; expected names from {sorted(names)}"
            )
        entries = dict(entries)
        if "follow_gains" in entries:
            entries["follow_gains"] = tuple(float(g) for g in entries["follow_gains"])
        return cls(**entries)

    @staticmethod
    def parse_changes(items) -> dict:
        """``["sampler=ddpm", "num_candidates=1", "warm_start=null"]`` → typed changes (ints, floats,
        ``null``/``none`` → None, ``true``/``false``), for command lines.

        Examples:
            >>> PlannerSpec.parse_changes(["sampler=ddim", "num_sample_steps=3", "warm_start=null"])
            {'sampler': 'ddim', 'num_sample_steps': 3, 'warm_start': None}
            >>> PlannerSpec.parse_changes(["sampler"])
            Traceback (most recent call last):
            ...
            ValueError: planner change 'sampler': expected NAME=VALUE
        """
        out = {}
        for item in items:
            if "=" not in item:
                raise ValueError(f"planner change {item!r}: expected NAME=VALUE")
            name, text = item.split("=", 1)
            value = {"none": None, "null": None, "true": True, "false": False}.get(
                text.lower(), text
            )
            for cast in (int, float):
                if isinstance(value, str):
                    try:
                        value = cast(value)
                    except ValueError:
                        pass
            out[name] = value
        return out

    def replace(self, **changes) -> PlannerSpec:
        """A copy with ``changes`` (unknown names are an error)."""
        return PlannerSpec.from_dict({**self.to_dict(), **changes})

    def build(
        self,
        variant: str,
        diffusion_model: TrajectoryDiffusion,
        normalization=None,
        *,
        return_predictor=None,
        vaes: dict | None = None,
        action_spec=None,
        **keys,
    ) -> DADPPlanner:
        """The planner of ``variant`` (``"diffuser"``, ``"dadp-f"``, ...) over the trained parts:
        its :class:`~torchrl_dadp.modules.PlanProposal`, its action rule and the
        :class:`~torchrl_dadp.modules.DADPPlanner` that executes them.

        ``normalization``: the :class:`~torchrl_dadp.normalization.Normalization` the parts were
        trained with (or a ``{field: normalizer}`` mapping); ``vaes``: ``{"forward": ...,
        "inverse": ...}`` (the variants that need one); ``return_predictor`` ranks candidates
        (without it, or a rollout ranker, one plan is sampled)."""
        from torchrl_dadp.modules.guidance import DynamicsEnergy, make_guide

        layout = diffusion_model.layout
        normalization = as_normalization(normalization)
        dtype = None if self.energy_dtype is None else getattr(torch, self.energy_dtype)
        energies = {k: DynamicsEnergy(v, layout, dtype=dtype) for k, v in (vaes or {}).items()}
        options = self._alignment(variant, layout, vaes or {}, energies, normalization, action_spec)
        guide, pre_guide = make_guide(
            variant,
            return_predictor=return_predictor,
            forward_energy=energies.get("forward"),
            inverse_energy=energies.get("inverse"),
            process=diffusion_model.process,
            alpha=self.alpha,
            lam=self.lam,
            beta=self.beta,
            beta_f=self.beta_forward,
            beta_i=self.beta_inverse,
            compile=self.compile,
            guide_options=options["guide"],
        )
        if self.action_mode == "inverse" and "inverse" not in (vaes or {}):
            raise ValueError(
                "action_mode='inverse' needs the run's inverse dynamics VAE (vaes['inverse'])"
            )
        proposal = PlanProposal(
            diffusion_model,
            horizon=self.horizon,
            guide=guide,
            pre_guide=pre_guide,
            return_predictor=return_predictor,
            ranker=options["ranker"],
            num_candidates=self.num_candidates,
            x0_hook=options["x0_hook"],
            refine=options["refine"],
            warm_start=self.warm_start,
            sampler=self.sampler,
            num_sample_steps=self.num_sample_steps,
            eta=self.eta,
            seed=self.seed,
            normalization=normalization,
            goal_speed=self.goal_speed,
            goal_hold=self.goal_hold,
            goal_arrival=self.goal_arrival,
        )
        rule = make_action_rule(
            self.action_mode,
            layout,
            follow_gains=self.follow_gains,
            lookahead=self.lookahead,
            inverse_vae=(vaes or {}).get("inverse") if self.action_mode == "inverse" else None,
            inverse_index=self.inverse_index,
            normalization=normalization,
        )
        return DADPPlanner(
            proposal,
            action_mode=rule,
            replan_every=self.replan_every,
            goal_key=self.goal_key,
            action_spec=action_spec,
            **keys,  # observation_key, action_key, plan_key
        )

    def _alignment(self, variant, layout, vaes, energies, normalization, action_spec) -> dict:
        """The guide options and feasibility objects of the alignment settings; all ``None`` for
        ``"diffuser"`` / ``"diffuser-value"``, which stay the paper's ablation."""
        from torchrl_dadp.modules.feasibility import (
            ConsistencyProjection,
            ModelRollout,
            RolloutRanker,
        )

        def need(kind, what):
            if kind not in vaes:
                raise ValueError(f"{what} needs the run's {kind} dynamics VAE")
            return vaes[kind]

        guide = {
            "schedule": self.schedule,
            "gate_steps": self.gate_steps,
            "max_variance": self.max_variance,
            "target": self.guide_target,
            "n_guide_steps": self.n_guide_steps,
            "final_step": self.final_step,
            "max_shift": self.max_shift,
        }
        out = {"guide": None, "x0_hook": None, "refine": None, "ranker": None}
        if variant in ("diffuser", "diffuser-value"):
            return out
        out["guide"] = guide
        low, high = _normalized_action_bounds(layout, normalization, action_spec)
        if self.rollout is not None:
            out["x0_hook"] = ModelRollout(
                need("forward", f"rollout={self.rollout!r}"),
                layout,
                inverse_vae=need("inverse", "rollout='track'") if self.rollout == "track" else None,
                mode=self.rollout,
                steps=self.rollout_steps,
                mix=self.rollout_mix,
                action_low=low,
                action_high=high,
            )
        if self.projection_steps > 0:
            kinds = {
                "dadp-f": ("forward",),
                "dadp-i": ("inverse",),
                "dadp-fi": ("forward", "inverse"),
            }[variant]
            frozen = None
            if self.projection_hold == "positions":
                frozen = torch.zeros(layout.transition_dim, dtype=torch.bool)
                start = layout.observation_slice.start
                frozen[start : start + layout.action_dim] = True
            elif self.projection_hold is not None:
                raise ValueError(
                    f"projection_hold must be None or 'positions', got {self.projection_hold!r}"
                )
            for kind in kinds:
                need(kind, f"projection of {variant}")
            out["refine"] = ConsistencyProjection(
                forward_energy=energies.get("forward") if "forward" in kinds else None,
                inverse_energy=energies.get("inverse") if "inverse" in kinds else None,
                beta_f=self.projection_beta if "forward" in kinds else 0.0,
                beta_i=self.projection_beta if "inverse" in kinds else 0.0,
                steps=self.projection_steps,
                lr=self.projection_lr,
                proximity=self.projection_proximity,
                frozen=frozen,
            )
        if self.ranking == "rollout":
            out["ranker"] = RolloutRanker(need("forward", "ranking='rollout'"), layout)
        elif self.ranking != "return":
            raise ValueError(f"ranking must be 'return' or 'rollout', got {self.ranking!r}")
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


def _eval_seed(cfg) -> int:
    """``eval.seed``; ``null``: ``1000 * seed`` (:func:`torchrl_dadp.runtime.eval_seed`)."""
    from torchrl_dadp.runtime import eval_seed

    seed = _section(cfg, "eval")["seed"]
    return eval_seed(seed, cfg["seed"] if seed is None else 0)


def _section(cfg, name: str) -> dict:
    """``cfg[name]`` as a plain dict (OmegaConf sections resolved)."""
    section = cfg.get(name)
    if section is None:
        raise KeyError(f"planner settings: the config has no {name!r} section")
    if not isinstance(section, dict):
        from omegaconf import OmegaConf

        section = OmegaConf.to_container(section, resolve=True)
    return section
