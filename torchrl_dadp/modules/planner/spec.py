"""The planner's settings: everything besides the trained networks that makes a planner.

:class:`PlannerSpec` is the one list of planner settings, their defaults and their checks. The
DADP app reads it from its config and writes it next to its checkpoints
(``checkpoints/planner.json``); :func:`torchrl_dadp.load_planner` reads it back, and
:func:`~torchrl_dadp.modules.planner.make_planner` makes the planner of a variant from it.
"""

from __future__ import annotations

import dataclasses

from torchrl_dadp._checks import check_value
from torchrl_dadp.modules.defaults import PLANNER
from torchrl_dadp.modules.guidance import SCHEDULES, TARGETS
from torchrl_dadp.modules.planner.action_rules import ACTION_MODES

__all__ = ["PlannerSpec", "parse_changes"]

# the settings that take one of a few names, and those names
CHOICES = {
    "action_mode": ACTION_MODES,
    "sampler": ("ddpm", "ddim"),
    "inverse_index": ("step", "nearest"),
    "schedule": SCHEDULES,
    "guide_target": TARGETS,
    "final_step": ("zero", "clipped"),
    "rollout": (None, "actions", "track"),
    "projection_hold": (None, "positions"),
    "ranking": ("return", "rollout"),
    "energy_dtype": (None, "float32", "bfloat16"),
}


# every other field's rule (torchrl_dadp._checks.RULES: the table the apps' checks share); "?"
# accepts None, described as NONE_MEANS says
RULES = {
    "horizon": "count",
    "goal_key": "key?",
    "num_candidates": "count",
    "replan_every": "count?",
    "follow_gains": "gains",
    "lookahead": "non_negative",
    "warm_start": "count0?",
    "num_sample_steps": "count?",
    "eta": "unit",
    "seed": "seed",
    "alpha": "non_negative",
    "lam": "non_negative",
    "beta": "non_negative",
    "beta_forward": "non_negative?",
    "beta_inverse": "non_negative?",
    "compile": "bool",
    "gate_steps": "count?",
    "max_variance": "positive?",
    "n_guide_steps": "count",
    "max_shift": "positive?",
    "rollout_steps": "count",
    "rollout_mix": "fraction",
    "projection_steps": "count0",
    "projection_lr": "positive",
    "projection_beta": "non_negative",
    "projection_proximity": "non_negative",
    "goal_speed": "positive?",
    "goal_hold": "positive?",
    "goal_arrival": "positive?",
}
NONE_MEANS = {
    "replan_every": "None (plan once)",
    "num_sample_steps": "None (every diffusion step)",
    "warm_start": "None (no warm start)",
    "beta_forward": "None (beta)",
    "beta_inverse": "None (beta)",
    "goal_key": "None (no goal)",
}


@dataclasses.dataclass
class PlannerSpec:
    """Everything besides the trained networks that makes a :class:`DADPPlanner`: a run's planner.

    The DADP app writes it next to its checkpoints (``checkpoints/planner.json``);
    :func:`torchrl_dadp.load_planner` reads it back, so the planner it returns is the one the
    app evaluated; :func:`~torchrl_dadp.modules.planner.make_planner` builds it. Guidance:
    ``alpha`` (α), ``lam`` (λ), ``beta`` (β, or ``beta_forward`` / ``beta_inverse`` per
    variant), Eq. 18–19. A setting out of its range fails here, with its name and what was
    expected, not once planning.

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
    num_candidates: int = PLANNER.num_candidates
    replan_every: int | None = PLANNER.replan_every
    action_mode: str = PLANNER.action_mode
    follow_gains: tuple[float, float] = PLANNER.follow_gains
    lookahead: float = PLANNER.lookahead
    warm_start: int | None = None
    sampler: str = PLANNER.sampler
    num_sample_steps: int | None = None
    eta: float = PLANNER.eta
    seed: int = PLANNER.seed
    alpha: float = PLANNER.alpha
    lam: float = PLANNER.lam
    beta: float = PLANNER.beta
    beta_forward: float | None = None
    beta_inverse: float | None = None
    energy_dtype: str | None = None
    compile: bool = PLANNER.compile
    # alignment options beyond Eq. 19 (docs/alignment.md); the defaults are the paper's planner
    schedule: str = PLANNER.schedule
    gate_steps: int | None = None
    max_variance: float | None = None
    guide_target: str = PLANNER.guide_target
    n_guide_steps: int = PLANNER.n_guide_steps
    final_step: str = PLANNER.final_step
    max_shift: float | None = None
    rollout: str | None = None
    rollout_steps: int = PLANNER.rollout_steps
    rollout_mix: float = PLANNER.rollout_mix
    projection_steps: int = 0
    projection_lr: float = PLANNER.projection_lr
    projection_beta: float = PLANNER.projection_beta
    projection_proximity: float = PLANNER.projection_proximity
    projection_hold: str | None = None
    ranking: str = PLANNER.ranking
    inverse_index: str = PLANNER.inverse_index
    goal_speed: float | None = None
    goal_hold: float | None = None
    goal_arrival: float | None = None

    def __post_init__(self) -> None:
        """Refuse counts, weights and names that would fail, or plan nonsense, only once planning."""
        for name, rule in RULES.items():
            check_value(name, getattr(self, name), rule, none=NONE_MEANS.get(name, "None"))
        for name, choices in CHOICES.items():
            if getattr(self, name) not in choices:
                raise ValueError(f"{name}={getattr(self, name)!r}: expected one of {list(choices)}")
        if self.schedule == "gated" and self.gate_steps is None:
            raise ValueError("schedule='gated' needs gate_steps (an integer >= 1)")
        if self.goal_arrival is not None and self.warm_start is None:
            raise ValueError(
                "goal_arrival reads the previous plan of a warm-started replan: set warm_start too"
            )

    def to_dict(self) -> dict:
        """The settings as a JSON-ready dict (what ``planner.json`` stores)."""
        out = dataclasses.asdict(self)
        out["follow_gains"] = list(self.follow_gains)
        return out

    @classmethod
    def from_dict(cls, entries: dict) -> PlannerSpec:
        """The spec of ``entries`` (the other fields at their defaults); an unknown name or a value out of range raises a ``ValueError`` naming it."""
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

    def replace(self, **changes) -> PlannerSpec:
        """A copy with ``changes`` (unknown names are an error)."""
        return PlannerSpec.from_dict({**self.to_dict(), **changes})


def parse_changes(items) -> dict:
    """``["sampler=ddpm", "num_candidates=1", "warm_start=null"]`` → typed changes (ints, floats,
    ``null``/``none`` → None, ``true``/``false``), for command lines.

    Examples:
        >>> parse_changes(["sampler=ddim", "num_sample_steps=3", "warm_start=null"])
        {'sampler': 'ddim', 'num_sample_steps': 3, 'warm_start': None}
        >>> parse_changes(["sampler"])
        Traceback (most recent call last):
        ...
        ValueError: planner change 'sampler': expected NAME=VALUE
    """
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"planner change {item!r}: expected NAME=VALUE")
        name, text = item.split("=", 1)
        value = {"none": None, "null": None, "true": True, "false": False}.get(text.lower(), text)
        for cast in (int, float):
            if isinstance(value, str):
                try:
                    value = cast(value)
                except ValueError:
                    pass
        out[name] = value
    return out
