"""The DADP planner: Algorithm 1 as a TorchRL policy (a ``TensorDictModuleBase``).

The planner is three parts: a :class:`~torchrl_dadp.modules.PlanProposal` (at a
replanning step: normalize the current observation and goal, sample ``num_candidates``
guided trajectories with s_0 = current state and s_T = goal, Eq. 18–20, rank them by J,
un-normalize the best), an :class:`~torchrl_dadp.modules.planner.action_rules.ActionRule` (the
action of this step from the plan in execution) and :class:`DADPPlanner`, which keeps the
TensorDict state, the replanning schedule (``replan_every = k`` executes each plan open loop
for k steps, the paper's §4.4; ``1`` is closed-loop control), the primer and the projection
of the action on the env's bounds.

The plan in execution is TensorDict state, as TorchRL's ``TdMpc2Planner`` keeps
its own: the planner reads ``("planner", "_plan" | "_step" | "_progress")`` from
its input and writes their next values under ``"next"``, so a rollout carries each
env's plan from step to step (``("planner", "trajectory")`` and ``("planner",
"step")`` report the plan and its step index used at each step). ``env.append_transform(
planner.make_tensordict_primer())`` gives an env those entries (``step = -1``: no
plan yet, at every reset); a new plan starts at ``is_init`` (TorchRL's
``InitTracker``), at a primed reset, or every step when the input has no state.
The module itself holds no plan: two rollouts, or two calls on the same input,
never share one.

Sampling follows TorchRL's interaction type (:class:`~torchrl_dadp.modules.PlanProposal`:
seeded noise under the deterministic types). The action rules are the small modules of
:mod:`torchrl_dadp.modules.planner.action_rules` (``"plan"``, ``"track"``, ``"follow"``, ``"inverse"``);
the feasibility options (``x0_hook``, ``refine``, ``ranker``) are the proposal's.

Actions are clamped to the action bounds; a non-finite action (a diverged
model) is replaced by zeros with a warning and counted in ``fallbacks``.
"""

from __future__ import annotations

import warnings

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_dadp._checks import MissingEntryError, entry_names
from torchrl_dadp.modules.defaults import PLANNER
from torchrl_dadp.modules.planner.action_rules import ActionRule, make_action_rule
from torchrl_dadp.modules.planner.proposal import PlanProposal

__all__ = ["DADPPlanner"]

_RULE_SETTINGS = ("follow_gains", "lookahead", "inverse_vae", "inverse_index")


class DADPPlanner(TensorDictModuleBase):
    """Diffusion planner policy: ``observation`` (+ goal) → ``action`` and the chosen plan.

    Args:
        proposal (PlanProposal or TrajectoryDiffusion): the planning call; a trained model is
            wrapped in a :class:`~torchrl_dadp.modules.PlanProposal` made with ``horizon`` and
            the proposal's settings among ``**settings``.

    Keyword Args:
        action_mode (str or ActionRule): ``"plan"``, ``"track"``, ``"follow"``, ``"inverse"``
            (:func:`~torchrl_dadp.modules.planner.action_rules.make_action_rule`, with ``follow_gains``,
            ``lookahead``, ``inverse_vae``, ``inverse_index`` among ``**settings``), or a rule.
            Defaults to ``"plan"``.
        replan_every (int or None): environment steps per plan. Defaults to ``1``;
            ``None`` plans once per episode (Diffuser's Maze2D evaluation).
        goal_key (NestedKey, optional): goal entry (e.g. ``"desired_goal"``), inpainted as the
            last planned state.
        action_spec: a TorchRL bounded spec (``env.action_spec``) whose bounds clamp the actions;
            without one ``action_low`` and ``action_high`` (floats or tensors; ``-1`` and ``1``).
        observation_key, action_key, plan_key: TensorDict keys.
        **settings: the proposal's keywords (``horizon``, ``guide``, ``return_predictor``,
            ``num_candidates``, ``warm_start``, ``normalization``, ``sampler``, ``seed``, ...) when
            ``proposal`` is a model, and the action rule's.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl_dadp.modules import TemporalUnet, TrajectoryDiffusion, TransitionLayout
        >>> model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4)
        >>> planner = DADPPlanner(model, horizon=8, num_candidates=4)
        >>> td = planner(TensorDict({"observation": torch.zeros(3, 4)}, [3]))
        >>> td["action"].shape, td["planner", "trajectory"].shape, td["next", "planner", "_step"].tolist()
        (torch.Size([3, 2]), torch.Size([3, 8, 6]), [[1], [1], [1]])
    """

    step_key = ("planner", "step")
    # the state carried from step to step: private entries (a leading "_"), which TorchRL's
    # step_mdp never keeps from the root, so a stale plan cannot pass for the current one
    state_keys = {name: ("planner", f"_{name}") for name in ("plan", "step", "progress")}

    def __init__(
        self,
        proposal,
        *,
        action_mode: str | ActionRule = PLANNER.action_mode,
        replan_every: int | None = PLANNER.replan_every,
        goal_key: NestedKey | None = None,
        action_spec=None,
        action_low: float | torch.Tensor = -1.0,
        action_high: float | torch.Tensor = 1.0,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        plan_key: NestedKey = ("planner", "trajectory"),
        **settings,
    ):
        super().__init__()
        rule_settings = {k: settings.pop(k) for k in _RULE_SETTINGS if k in settings}
        if not isinstance(proposal, PlanProposal):
            proposal = PlanProposal(proposal, **settings)
        elif settings:
            raise TypeError(f"DADPPlanner: {sorted(settings)} are settings of a PlanProposal")
        _check_replan_every(replan_every, proposal.horizon)
        self.proposal, self.replan_every, self.goal_key = proposal, replan_every, goal_key
        self.action_rule = make_action_rule(
            action_mode, self.layout, normalization=proposal.normalization, **rule_settings
        )
        if action_spec is not None:
            action_low, action_high = action_spec.space.low, action_spec.space.high
        for name, bound in (("action_low", action_low), ("action_high", action_high)):
            bound = torch.as_tensor(bound, dtype=torch.float32)
            self.register_buffer(name, bound.expand(self.layout.action_dim).clone())
        self.observation_key, self.action_key, self.plan_key = observation_key, action_key, plan_key
        state = list(self.state_keys.values())
        self.in_keys = [observation_key, "is_init", *state, *([goal_key] if goal_key else [])]
        self.out_keys = [action_key, plan_key, self.step_key, *(_next(k) for k in state)]
        self.fallbacks, self._warned = 0, set()

    # the proposal's parts, read through the planner
    layout = property(lambda self: self.proposal.layout, doc="The plans' transition layout.")
    horizon = property(lambda self: self.proposal.horizon, doc="The plans' length H.")
    guide = property(lambda self: self.proposal.guide, doc="The proposal's guide (Eqs. 18–20).")
    normalization = property(
        lambda self: self.proposal.normalization, doc="Raw units ↔ the models' units."
    )
    action_mode = property(lambda self: self.action_rule.mode, doc="The action rule's name.")

    def make_tensordict_primer(self):
        """The TorchRL ``TensorDictPrimer`` that gives an env this planner's state entries:
        ``env.append_transform(planner.make_tensordict_primer())``; the plan (zeros), its step
        (``-1``: no plan yet) and the ``"follow"`` progress, reset with the env."""
        return _primer(self.state_keys, self.horizon, self.layout.transition_dim)

    task: str | None = None  # the task it was trained on (load_planner sets it), named in errors

    def check_env(self, env) -> DADPPlanner:
        """Refuse an env whose observation, goal or action sizes are not the planner's."""
        keys = {"observation_key": self.observation_key, "action_key": self.action_key}
        check_env_sizes(self.layout, env, goal_key=self.goal_key, task=self.task, **keys)
        return self

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = _entry(tensordict, self.observation_key)
        _check_size(self, "an observation", obs.shape[-1], self.layout.observation_dim)
        batch, home = obs.shape[:-1], obs.device  # outputs go back to the input's device
        device = self.action_low.device
        obs = obs.reshape(-1, obs.shape[-1]).to(device=device, dtype=self.action_low.dtype)
        n = obs.shape[0]
        goal = None
        if self.goal_key is not None:
            goal = _entry(tensordict, self.goal_key).reshape(n, -1).to(obs)
            _check_size(self, "a goal", goal.shape[-1], self.layout.observation_dim, at_most=True)
        plans, steps, progress, fresh = _state(self, tensordict, n, device)
        need = fresh if self.replan_every is None else fresh | (steps >= self.replan_every)
        cold = need if self.proposal.warm_start is None else fresh
        for group in (need & cold, need & ~cold):  # from noise, then warm-started
            if bool(group.any()):
                rows = group.nonzero().squeeze(-1)
                init = (
                    None
                    if bool(cold[rows].all())
                    else self.proposal.shift(plans[rows], steps[rows])
                )
                g = None if goal is None else goal[rows]
                reads = init is not None and getattr(self.proposal, "goal_arrival", None)
                previous = {"previous": plans[rows]} if reads else {}  # the plans it replaces
                plans[rows] = self.proposal(obs[rows], g, init, **previous)
                steps[rows], progress[rows] = 0, 0
        action, progress = self.action_rule(obs, plans, steps, progress)
        finite = torch.isfinite(action).all(-1)
        if not bool(finite.all()):  # a diverged model: zeros, and a new plan next time
            self.fallbacks += int((~finite).sum())
            warnings.warn(_NON_FINITE.format(int((~finite).sum())), RuntimeWarning, stacklevel=2)
            action = torch.where(finite[:, None], action, torch.zeros_like(action))
        action = torch.maximum(torch.minimum(action, self.action_high), self.action_low)
        plans = plans.reshape(*batch, self.horizon, -1)
        out = {
            self.action_key: action.reshape(*batch, -1),
            self.plan_key: plans,
            self.step_key: steps.reshape(*batch, 1),
            _next(self.state_keys["plan"]): plans,
            _next(self.state_keys["step"]): torch.where(finite, steps + 1, -1).reshape(*batch, 1),
            _next(self.state_keys["progress"]): progress.reshape(*batch, 1),
        }
        return tensordict.update({key: value.to(home) for key, value in out.items()})


def _state(planner, tensordict, n, device):
    """``(plans [n, H, D], steps [n], progress [n], fresh [n])`` from the input; ``fresh``:
    no plan yet (``steps = -1``, or no state entries) or a new episode (``is_init``)."""
    shape = (n, planner.horizon, planner.layout.transition_dim)
    plans, steps, progress, is_init, missing = _read_state(tensordict, planner.state_keys, shape)
    if missing and planner.replan_every != 1:
        message = _NO_STATE.format(planner.state_keys, planner.replan_every)
        if is_init is not None and not bool(is_init.all()):  # mid-episode: the plan was lost
            raise RuntimeError(f"DADPPlanner: {message}")
        if is_init is None and "state" not in planner._warned:  # one call, or no InitTracker
            planner._warned.add("state")
            warnings.warn(f"DADPPlanner: {message}", UserWarning, stacklevel=3)
    if is_init is None and bool((steps >= 0).any()) and "is_init" not in planner._warned:
        planner._warned.add("is_init")
        warnings.warn(f"DADPPlanner: {_NO_INIT}", UserWarning, stacklevel=3)
    fresh = steps < 0 if is_init is None else (steps < 0) | is_init.reshape(n).bool()
    return plans.to(device), steps.to(device), progress.to(device), fresh.to(device)


def _entry(tensordict, key: NestedKey):
    """``tensordict[key]``, or a ``KeyError`` naming the key and the keys the input has."""
    value = tensordict.get(key, None)
    if value is None:
        raise MissingEntryError(
            f"DADPPlanner: the input has no {key!r} entry (it has {entry_names(tensordict)}); "
            "name the entries with observation_key= / goal_key= / action_key="
        )
    return value


def _describe(layout, task) -> str:
    task = f" of {task!r}" if task else ""
    return (
        f"the planner{task} (observation size {layout.observation_dim}, action size "
        f"{layout.action_dim})"
    )


def _check_size(planner, what: str, size: int, expected: int, *, at_most: bool = False) -> None:
    if size > expected if at_most else size != expected:
        bound = "at most " if at_most else ""
        raise ValueError(
            f"{_describe(planner.layout, planner.task)} got {what} of size {size}; expected "
            f"{bound}{expected} (a planner trained on another task?)"
        )


def check_env_sizes(
    layout, env, *, observation_key="observation", action_key="action", goal_key=None, task=None
) -> None:
    """Refuse an env whose observation, goal or action sizes are not those of a planner over
    ``layout``: one ``ValueError`` naming the planner's task and sizes and the env's."""

    def size(spec, key):
        entry = spec.get(key, None) if hasattr(spec, "get") else None
        return None if entry is None else int(entry.shape[-1])

    sizes = {
        "observation": size(env.observation_spec, observation_key),
        "action": size(env.full_action_spec, action_key),
    }
    if goal_key is not None:
        sizes["goal"] = size(env.observation_spec, goal_key)
    fits = (
        sizes["observation"] == layout.observation_dim
        and sizes["action"] == layout.action_dim
        and (goal_key is None or (sizes["goal"] or 10**9) <= layout.observation_dim)
    )
    if not fits:
        name = getattr(env, "env_name", None) or type(env).__name__
        shown = ", ".join(
            f"{k} {'missing' if v is None else f'size {v}'}" for k, v in sizes.items()
        )
        raise ValueError(f"{_describe(layout, task)} does not fit the env {name!r} ({shown})")


def _next(key: NestedKey) -> tuple:
    return ("next", *((key,) if isinstance(key, str) else key))


def _check_replan_every(replan_every, horizon: int) -> None:
    if replan_every is not None and not 1 <= replan_every <= horizon:
        raise ValueError(f"replan_every must be in [1, horizon={horizon}], got {replan_every}")


def _read_state(tensordict, keys: dict, shape: tuple):
    """The planner's state entries of ``tensordict`` as copies (a new plan's when missing)."""
    n = shape[0]
    state = {k: tensordict.get(key, None) for k, key in keys.items()}
    missing = state["plan"] is None or state["step"] is None
    if missing:
        state["plan"], state["step"] = torch.zeros(shape), torch.full((n,), -1)
    if state["progress"] is None:
        state["progress"] = torch.zeros(n, dtype=torch.long)
    plans = state["plan"].reshape(shape).to(torch.float32, copy=True)
    steps, progress = (state[k].reshape(n).to(torch.long, copy=True) for k in ("step", "progress"))
    return plans, steps, progress, tensordict.get("is_init", None), missing


def _primer(keys: dict, horizon: int, transition_dim: int):
    from torchrl.data import Unbounded
    from torchrl.envs import TensorDictPrimer

    specs = {
        keys["plan"]: Unbounded(shape=(horizon, transition_dim)),
        keys["step"]: Unbounded(shape=(1,), dtype=torch.int64),
        keys["progress"]: Unbounded(shape=(1,), dtype=torch.int64),
    }
    return TensorDictPrimer(
        specs,
        default_value={keys["plan"]: 0.0, keys["step"]: -1, keys["progress"]: 0},
        expand_specs=True,
    )


_NON_FINITE = "DADPPlanner: non-finite action for {} env(s); emitting zeros instead"
_NO_STATE = (
    "the input has no {0[plan]} / {0[step]} entries, so the plan in execution would be lost "
    "at every step (replan_every={1}); add env.append_transform(planner.make_tensordict_primer()), "
    "or pass auto_register_policy_transforms=True to TorchRL's Collector"
)
_NO_INIT = (
    "the input has no 'is_init' entry: add TorchRL's InitTracker() to the env so that a new "
    "episode always starts a new plan"
)
