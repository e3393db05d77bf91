"""Action rules: how a planner turns the plan in execution into the action of this step.

Each rule is a small module called as ``rule(observation, plan, step, progress) -> (action,
progress)`` on raw (un-normalized) tensors: ``observation [n, obs_dim]`` the state the env
reports, ``plan [n, H, D]`` the plan packed by the rule's layout, ``step [n]`` the index of the
current step in it, ``progress [n]`` the rule's own state (the path index of
:class:`FollowPath`; the others pass it through). :class:`~torchrl_dadp.modules.DADPPlanner`
holds one and clamps what it returns to the action bounds.

* :class:`PlannedActions` (``"plan"``): the planned action of the current step.
* :class:`TrackPlan` (``"track"``): Diffuser's Maze2D rule ``a = (p' − p) + (v' − v)``.
* :class:`FollowPath` (``"follow"``): the PD controller of the Maze2D data along the path.
* :class:`InverseDynamicsActions` (``"inverse"``): ``a_t = M_i(s_t, s^{plan}_{t+1})``, the
  inverse model fed the state the simulator reached and the planned next state (Decision
  Diffuser's execution): the plan's states are executed, not its actions.
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_dadp.modules.defaults import PLANNER
from torchrl_dadp.modules.layout import TransitionLayout
from torchrl_dadp.normalization import as_normalization

__all__ = [
    "ACTION_MODES",
    "ActionRule",
    "PlannedActions",
    "TrackPlan",
    "FollowPath",
    "InverseDynamicsActions",
    "make_action_rule",
]

ACTION_MODES = ("plan", "track", "follow", "inverse")


class ActionRule(nn.Module):
    """Base class: ``(observation, plan, step, progress) -> (action, progress)``, raw units."""

    mode: str = ""

    def __init__(self, layout: TransitionLayout):
        super().__init__()
        self.layout = layout

    def check_layout(self, layout: TransitionLayout) -> None:
        """Raise if this rule cannot act on plans of ``layout``."""
        if layout != self.layout:
            raise ValueError(
                f"{type(self).__name__} was made for {self.layout}, the planner's is {layout}"
            )


class _PositionVelocity(ActionRule):
    def check_layout(self, layout: TransitionLayout) -> None:
        super().check_layout(layout)
        if layout.observation_dim < 2 * layout.action_dim:
            raise ValueError(
                f"action_mode={self.mode!r} needs observations (position, velocity) of 2 * action_dim entries"
            )


class PlannedActions(ActionRule):
    """The planned action of the current step (locomotion; the plan's own actions)."""

    mode = "plan"

    def forward(self, observation, plan, step, progress):
        _, act = self.layout.unpack(plan)
        idx = torch.arange(plan.shape[0], device=plan.device)
        return act[idx, step.clamp_max(plan.shape[-2] - 1)], progress


class TrackPlan(_PositionVelocity):
    """Diffuser's Maze2D rule ``a = (p' − p) + (v' − v)`` towards the next planned state
    (positions and velocities are the first and second ``action_dim`` observation entries),
    holding the last planned position with zero velocity once the plan is used up."""

    mode = "track"

    def forward(self, observation, plan, step, progress):
        obs, _ = self.layout.unpack(plan)
        horizon, a = plan.shape[-2], self.layout.action_dim
        idx = torch.arange(plan.shape[0], device=plan.device)
        nxt = step + 1
        target = obs[idx, nxt.clamp_max(horizon - 1)].clone()
        target[nxt >= horizon, a : 2 * a] = 0.0  # past the plan: hold the last position
        action = (target[:, :a] - observation[:, :a]) + (
            target[:, a : 2 * a] - observation[:, a : 2 * a]
        )
        return action, progress


class FollowPath(_PositionVelocity):
    """PD control along the planned path, ``a = k_p (p* − p) − k_d v`` (the Maze2D data's controller).

    ``p*`` is the first planned position at least ``lookahead`` away beyond the planned point
    nearest to the agent (progress along the plan never goes back). Unlike :class:`TrackPlan`
    it does not fall behind a plan that dwells and then hurries; it still runs into any wall
    the plan crosses. Neither the planned actions nor the planned velocities reach the env.
    """

    mode = "follow"

    def __init__(
        self,
        layout: TransitionLayout,
        *,
        gains: tuple[float, float] = PLANNER.follow_gains,
        lookahead: float = PLANNER.lookahead,
    ):
        super().__init__(layout)
        if lookahead < 0:
            raise ValueError(f"lookahead must be >= 0, got {lookahead}")
        self.gains = tuple(float(g) for g in gains)
        self.lookahead = float(lookahead)

    def forward(self, observation, plan, step, progress):
        a = self.layout.action_dim
        path = self.layout.unpack(plan)[0][..., :a]
        horizon = path.shape[-2]
        pos, vel = observation[:, :a], observation[:, a : 2 * a]
        index = torch.arange(horizon, device=plan.device)
        behind = index[None] < progress[:, None]
        dist = (path - pos[:, None]).norm(dim=-1)
        nearest = dist.masked_fill(behind, float("inf")).argmin(-1)
        progress = torch.maximum(progress, nearest)
        ahead = (index[None] > progress[:, None]) & (dist >= self.lookahead)
        # first qualifying point, else the plan's end
        first = torch.where(ahead, index[None], torch.full_like(dist, horizon, dtype=torch.long))
        target_index = first.min(-1).values.clamp_max(horizon - 1)
        target = path[torch.arange(plan.shape[0], device=plan.device), target_index]
        kp, kd = self.gains
        return kp * (target - pos) - kd * vel, progress


class InverseDynamicsActions(ActionRule):
    """``a_t = M_i(s_t, s^{plan}_{k+1})``: the inverse model between the reached state and the plan.

    ``s_t`` is the state the env reports (not the planned one), ``s^{plan}_{k+1}`` the planned
    state after the current plan step ``k``; both are normalized with the planner's
    normalization, M_i's action is de-normalized. Past the plan's end the last planned state is
    the target. With frequent replanning (``replan_every`` of a few steps, cheap with a warm
    start) this is Decision Diffuser's execution of a state plan.

    ``index="nearest"`` (an option beside Decision Diffuser's rule): ``k`` is not the step count
    but the planned state nearest to the reached one (normalized units, progress along the plan
    never going back, as :class:`FollowPath`), and the target is ``steps_ahead`` states beyond it.
    A plan whose first states do not continue from s_0 (a model that has not learned its
    conditioning: docs/alignment.md) is then executed from where the agent is on it.

    Args:
        inverse_vae: a trained :class:`~torchrl_dadp.modules.InverseDynamicsVAE` M_i.
        layout (TransitionLayout): how plans are packed.

    Keyword Args:
        normalization (Normalization): the normalization M_i was trained with (``None``: raw
            units).
        index (str): ``"step"`` (default) or ``"nearest"`` (above).
        steps_ahead (int): with ``"nearest"``, how many planned states beyond the nearest one the
            target is. Defaults to ``1``.
    """

    mode = "inverse"

    def __init__(
        self,
        inverse_vae,
        layout: TransitionLayout,
        *,
        normalization=None,
        index: str = PLANNER.inverse_index,
        steps_ahead: int = 1,
    ):
        super().__init__(layout)
        if index not in ("step", "nearest"):
            raise ValueError(f"index must be 'step' or 'nearest', got {index!r}")
        if not (isinstance(steps_ahead, int) and steps_ahead >= 1):
            raise ValueError(f"steps_ahead must be an int >= 1, got {steps_ahead!r}")
        self.index, self.steps_ahead = index, steps_ahead
        layout.check_vae(inverse_vae, kind="inverse", name="InverseDynamicsActions' inverse_vae")
        self.inverse_vae = inverse_vae
        self.normalization = as_normalization(normalization)

    def forward(self, observation, plan, step, progress):
        obs, _ = self.layout.unpack(plan)
        horizon = plan.shape[-2]
        idx = torch.arange(plan.shape[0], device=plan.device)
        observation = self.normalization.normalize("observation", observation)
        obs = self.normalization.normalize("observation", obs)
        if self.index == "nearest":
            dist = (obs - observation[:, None]).norm(dim=-1)
            behind = torch.arange(horizon, device=plan.device)[None] < progress[:, None]
            progress = torch.maximum(progress, dist.masked_fill(behind, float("inf")).argmin(-1))
            k = progress + self.steps_ahead - 1
        else:
            k = step
        target = obs[idx, (k + 1).clamp_max(horizon - 1)]
        with torch.no_grad():
            action = self.inverse_vae.predict(observation, target)
        return self.normalization.denormalize("action", action), progress


def make_action_rule(
    mode: str | ActionRule,
    layout: TransitionLayout,
    *,
    follow_gains: tuple[float, float] = PLANNER.follow_gains,
    lookahead: float = PLANNER.lookahead,
    inverse_vae=None,
    inverse_index: str = PLANNER.inverse_index,
    normalization=None,
) -> ActionRule:
    """The rule an ``action_mode`` names (``"plan"``, ``"track"``, ``"follow"``, ``"inverse"``),
    checked against ``layout``; an :class:`ActionRule` is checked and returned as is.

    Examples:
        >>> make_action_rule("follow", TransitionLayout(4, 2), lookahead=0.5).lookahead
        0.5
        >>> make_action_rule("inverse", TransitionLayout(4, 2))
        Traceback (most recent call last):
        ...
        ValueError: action_mode='inverse' needs the inverse dynamics VAE (inverse_vae=...)
    """
    if isinstance(mode, ActionRule):
        rule = mode
    elif mode == "plan":
        rule = PlannedActions(layout)
    elif mode == "track":
        rule = TrackPlan(layout)
    elif mode == "follow":
        rule = FollowPath(layout, gains=follow_gains, lookahead=lookahead)
    elif mode == "inverse":
        if inverse_vae is None:
            raise ValueError(
                "action_mode='inverse' needs the inverse dynamics VAE (inverse_vae=...)"
            )
        rule = InverseDynamicsActions(
            inverse_vae,
            layout,
            normalization=normalization,
            index=inverse_index,
        )
    else:
        raise ValueError(
            f"action_mode must be one of {list(ACTION_MODES)} or an ActionRule, got {mode!r}"
        )
    rule.check_layout(layout)
    return rule
