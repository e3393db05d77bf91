"""The planner's defaults, written once (the paper's planner, Algorithm 1).

:class:`~torchrl_dadp.modules.PlannerSpec` takes its fields' defaults from :data:`PLANNER`, and
so does every constructor that takes one of its settings (:class:`~torchrl_dadp.modules.PlanProposal`,
:class:`~torchrl_dadp.modules.DADPPlanner`, the action rules, :func:`~torchrl_dadp.modules.make_guide`,
:class:`~torchrl_dadp.modules.DADPGuide`, the feasibility options): a default is changed here or
nowhere. A leaf module, so that the networks, the guide and the planner can all read it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PLANNER", "PlannerDefaults"]


@dataclass(frozen=True)
class PlannerDefaults:
    """The default of each planner setting that has one (``None`` defaults, "off", are written
    where they are taken)."""

    num_candidates: int = 1  # one plan: nothing ranks candidates without J or a ranker
    replan_every: int = 1  # closed-loop control (the paper's §4.4 executes k = 1)
    action_mode: str = "plan"  # the planned actions
    follow_gains: tuple[float, float] = (10.0, 1.0)  # the Maze2D data controller's PD gains
    lookahead: float = 0.25  # follow: distance to the followed plan point
    inverse_index: str = "step"  # inverse: the next planned state
    sampler: str = "ddpm"
    eta: float = 0.0
    seed: int = 0
    alpha: float = 1.0  # α of Eq. 19
    lam: float = 0.0  # λ: no return guidance unless asked
    beta: float = 0.1  # β of Eq. 18
    compile: bool = False
    schedule: str = "paper"  # αΣ^i (Eq. 19)
    guide_target: str = "mean"  # g at μ (Algorithm 1)
    n_guide_steps: int = 1
    final_step: str = "zero"  # the last step unguided (Σ^0 = 0)
    rollout_steps: int = 1
    rollout_mix: float = 1.0
    projection_lr: float = 0.05
    projection_beta: float = 1.0
    projection_proximity: float = 0.0
    ranking: str = "return"  # J (Diffuser's sort_by_values)


PLANNER = PlannerDefaults()
