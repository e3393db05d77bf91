"""The DADP planner: Algorithm 1 as a TorchRL policy (a ``TensorDictModuleBase``).

At a replanning step the planner normalizes the current observation (and the
goal, when the task has one), samples ``num_candidates`` trajectories with
the guided reverse diffusion (constraints s_0 = current state, s_T = goal;
Eq. 20), ranks them by the return predictor J when there is one (Diffuser's
``sort_by_values``), keeps the best, and un-normalizes it. Between
replanning steps it executes the stored plan open loop (``replan_every = k``,
the paper's §4.4); ``replan_every = 1`` is closed-loop control.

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

Sampling follows TorchRL's interaction type: under ``ExplorationType.RANDOM``
(or none set) plans draw from the global RNG; under ``DETERMINISTIC``, ``MODE``
or ``MEAN`` every plan draws its noise from a generator seeded with ``seed``, so
the same input gives the same plan and action.

Action modes (each an :class:`~torchrl_dadp.modules.action_rules.ActionRule` the planner
holds; ``action_mode`` names one or is one):

* ``"plan"`` (locomotion): the planned action of the current step.
* ``"track"`` (Diffuser's Maze2D rule): ``a = (p' − p) + (v' − v)`` towards the
  next planned state (positions and velocities are the first and second
  ``action_dim`` observation entries), holding the last planned position
  with zero velocity once the plan is used up.
* ``"follow"`` (path following): the plan's positions as a path, executed
  by the PD controller that generated the Maze2D data,
  ``a = k_p (p* − p) − k_d v``, where ``p*`` is the first planned position at
  least ``lookahead`` away beyond the planned point nearest to the agent
  (progress along the plan never goes back). Unlike ``"track"`` it does not
  fall behind a plan that dwells and then hurries (the stall-then-jump plans
  of an undertrained model); it still runs into any wall the plan crosses.
* ``"inverse"`` (Decision Diffuser's execution): ``a = M_i(s, s^{plan}_{k+1})``, the
  inverse dynamics VAE (``inverse_vae``) between the reached state and the planned next one.

Feasibility options (off by default, :mod:`torchrl_dadp.modules.feasibility`): ``x0_hook``
(e.g. a rollout through M_f inside the loop), ``refine`` (a final consistency projection) and
``ranker`` (candidates ranked by a rollout of their actions instead of J).

Actions are clamped to the action bounds; a non-finite action (a diverged
model) is replaced by zeros with a warning and counted in ``fallbacks``.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_dadp.modules.action_rules import (
    ACTION_MODES,
    ActionRule,
    FollowPath,
    InverseDynamicsActions,
    PlannedActions,
    TrackPlan,
)
from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion

__all__ = ["DADPPlanner", "PlannerSpec"]

_DETERMINISTIC = (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN)


class DADPPlanner(TensorDictModuleBase):
    """Diffusion planner policy: ``observation`` (+ goal) → ``action`` and the chosen plan.

    Args:
        diffusion_model (TrajectoryDiffusion): the trained model (use its EMA weights).

    Keyword Args:
        horizon (int): plan length H.
        guide: a :class:`~torchrl_dadp.modules.DADPGuide` (or ``None``: unguided).
        pre_guide: Diffuser's :class:`~torchrl_dadp.modules.DiffuserValueGuide` (or ``None``).
        return_predictor: J, to rank candidates (``None``: keep the first).
        num_candidates (int): plans sampled per decision. Defaults to ``64``.
        replan_every (int or None): environment steps per plan. Defaults to ``1``;
            ``None`` plans once per episode (Diffuser's Maze2D evaluation).
        action_mode (str or ActionRule): ``"plan"``, ``"track"``, ``"follow"``, ``"inverse"``,
            or an :class:`~torchrl_dadp.modules.action_rules.ActionRule`. Defaults to ``"plan"``.
        inverse_vae: M_i, for ``action_mode="inverse"`` (normalized with the planner's normalizers).
        inverse_index (str): ``"step"`` (Decision Diffuser's: the next planned state) or
            ``"nearest"`` (the state after the planned one nearest to the agent).
        x0_hook, refine: :func:`~torchrl_dadp.modules.sample_loop`'s feasibility options
            (e.g. :class:`~torchrl_dadp.modules.ModelRollout`,
            :class:`~torchrl_dadp.modules.ConsistencyProjection`).
        ranker: ranks the candidates instead of J, ``ranker(plans [n, K, H, D], goal, goal_dims)``
            on normalized plans (e.g. :class:`~torchrl_dadp.modules.RolloutRanker`).
        follow_gains (tuple): ``(k_p, k_d)`` of ``"follow"``. Defaults to ``(10.0, 1.0)``
            (D4RL's Maze2D waypoint controller).
        lookahead (float): distance to the followed point, in position units. Defaults to ``0.25``.
        warm_start (int, optional): replanning warm start: the previous plan, shifted by the
            steps executed since, is noised to this diffusion step and denoised from there
            (``warm_start + 1`` of the N steps instead of N). ``None`` (default): every plan
            starts from noise. Episode starts always plan from noise.
        observation_normalizer, action_normalizer: the normalizers the model was trained with.
        goal_key (NestedKey, optional): goal entry (e.g. ``"desired_goal"``); inpainted as the last
            state, padded with zeros to ``observation_dim`` (Diffuser's ``(x, y, 0, 0)``).
        action_spec: a TorchRL bounded spec (``env.action_spec``): actions are clamped to its bounds.
        action_low, action_high: the bounds without a spec (floats or tensors). Default to ``-1`` and ``1``.
        sampler, num_sample_steps, eta: forwarded to :meth:`TrajectoryDiffusion.sample`.
        seed (int): the noise seed of deterministic interaction types. Defaults to ``0``.
        observation_key, action_key, plan_key: TensorDict keys.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl_dadp.modules import TemporalUnet, TransitionLayout
        >>> model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4)
        >>> planner = DADPPlanner(model, horizon=8, num_candidates=4)
        >>> td = planner(TensorDict({"observation": torch.zeros(3, 4)}, [3]))
        >>> td["action"].shape, td["planner", "trajectory"].shape, td["next", "planner", "_step"].tolist()
        (torch.Size([3, 2]), torch.Size([3, 8, 6]), [[1], [1], [1]])
    """

    step_key = ("planner", "step")
    # the state carried from step to step: private entries (a leading "_"), which TorchRL's
    # step_mdp never keeps from the root, so a stale plan cannot pass for the current one
    state_keys = {
        "plan": ("planner", "_plan"),
        "step": ("planner", "_step"),
        "progress": ("planner", "_progress"),
    }

    def __init__(
        self,
        diffusion_model: TrajectoryDiffusion,
        *,
        horizon: int,
        guide=None,
        pre_guide=None,
        return_predictor=None,
        num_candidates: int = 64,
        replan_every: int | None = 1,
        action_mode: Literal["plan", "track", "follow", "inverse"] | ActionRule = "plan",
        follow_gains: tuple[float, float] = (10.0, 1.0),
        lookahead: float = 0.25,
        inverse_vae=None,
        inverse_index: Literal["step", "nearest"] = "step",
        x0_hook=None,
        refine=None,
        ranker=None,
        warm_start: int | None = None,
        observation_normalizer=None,
        action_normalizer=None,
        goal_key: NestedKey | None = None,
        action_spec=None,
        action_low: float | torch.Tensor = -1.0,
        action_high: float | torch.Tensor = 1.0,
        sampler: Literal["ddpm", "ddim"] = "ddpm",
        num_sample_steps: int | None = None,
        eta: float = 0.0,
        seed: int = 0,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        plan_key: NestedKey = ("planner", "trajectory"),
    ):
        super().__init__()
        if num_candidates < 1 or (replan_every is not None and replan_every < 1):
            raise ValueError(
                f"num_candidates and replan_every must be >= 1, got {num_candidates}, {replan_every}"
            )
        if not isinstance(action_mode, ActionRule) and action_mode not in ACTION_MODES:
            raise ValueError(
                f"action_mode must be one of {list(ACTION_MODES)} or an ActionRule, got {action_mode!r}"
            )
        if action_mode == "inverse" and inverse_vae is None:
            raise ValueError(
                "action_mode='inverse' needs the inverse dynamics VAE (inverse_vae=...)"
            )
        if lookahead < 0:
            raise ValueError(f"lookahead must be >= 0, got {lookahead}")
        n_train = diffusion_model.process.num_steps
        if warm_start is not None and not 0 <= warm_start < n_train:
            raise ValueError(
                f"warm_start must be a diffusion step in [0, {n_train}), got {warm_start}"
            )
        if replan_every is not None and replan_every > horizon:
            raise ValueError(f"replan_every={replan_every} exceeds the plan horizon {horizon}")
        denoiser_check = getattr(diffusion_model.denoiser, "check_horizon", None)
        if denoiser_check is not None:
            denoiser_check(horizon)
        layout = diffusion_model.layout
        if isinstance(action_mode, ActionRule):
            rule = action_mode
        elif action_mode == "plan":
            rule = PlannedActions(layout)
        elif action_mode == "track":
            rule = TrackPlan(layout)
        elif action_mode == "follow":
            rule = FollowPath(layout, gains=follow_gains, lookahead=lookahead)
        else:
            rule = InverseDynamicsActions(
                inverse_vae,
                layout,
                observation_normalizer=observation_normalizer,
                action_normalizer=action_normalizer,
                index=inverse_index,
            )
        rule.check_layout(layout)
        self.action_rule = rule
        self.model = diffusion_model
        self.layout = layout
        self.horizon = horizon
        self.guide = guide
        self.pre_guide = pre_guide
        self.return_predictor = return_predictor
        self.num_candidates = num_candidates
        self.replan_every = replan_every
        self.action_mode = rule.mode
        self.x0_hook, self.refine, self.ranker = x0_hook, refine, ranker
        self.warm_start = warm_start
        self.observation_normalizer = observation_normalizer
        self.action_normalizer = action_normalizer
        self.goal_key = goal_key
        if action_spec is not None:
            action_low, action_high = action_spec.space.low, action_spec.space.high
        self.register_buffer(
            "action_low",
            torch.as_tensor(action_low, dtype=torch.float32).expand(layout.action_dim).clone(),
        )
        self.register_buffer(
            "action_high",
            torch.as_tensor(action_high, dtype=torch.float32).expand(layout.action_dim).clone(),
        )
        self.sample_kwargs = {"sampler": sampler, "num_sample_steps": num_sample_steps, "eta": eta}
        self.seed = int(seed)
        self.observation_key, self.action_key, self.plan_key = observation_key, action_key, plan_key
        state = list(self.state_keys.values())
        self.in_keys = [observation_key, "is_init", *state] + (
            [goal_key] if goal_key is not None else []
        )
        self.out_keys = [action_key, plan_key, self.step_key, *(_next(k) for k in state)]
        self.fallbacks = 0
        self._warned: set[str] = set()

    def make_tensordict_primer(self):
        """The TorchRL ``TensorDictPrimer`` that gives an env this planner's state entries.

        ``env.append_transform(planner.make_tensordict_primer())``: the plan (zeros), its
        step (``-1``: no plan yet) and the ``"follow"`` progress, reset with the env.
        """
        from torchrl.data import Unbounded
        from torchrl.envs import TensorDictPrimer

        keys = self.state_keys
        specs = {
            keys["plan"]: Unbounded(shape=(self.horizon, self.layout.transition_dim)),
            keys["step"]: Unbounded(shape=(1,), dtype=torch.int64),
            keys["progress"]: Unbounded(shape=(1,), dtype=torch.int64),
        }
        return TensorDictPrimer(
            specs,
            default_value={keys["plan"]: 0.0, keys["step"]: -1, keys["progress"]: 0},
            expand_specs=True,
        )

    # ------------------------------------------------------------------

    def _warn_once(self, what: str, message: str) -> None:
        if what not in self._warned:
            self._warned.add(what)
            warnings.warn(f"DADPPlanner: {message}", UserWarning, stacklevel=3)

    def _normalize_obs(self, x):
        return (
            x if self.observation_normalizer is None else self.observation_normalizer.normalize(x)
        )

    def _normalized_plans(self, plans: torch.Tensor) -> torch.Tensor:
        obs, act = self.layout.unpack(plans)
        if self.observation_normalizer is not None:
            obs = self.observation_normalizer.normalize(obs)
        if self.action_normalizer is not None:
            act = self.action_normalizer.normalize(act)
        return self.layout.pack(obs, act)

    def _plan(
        self, obs: torch.Tensor, goal: torch.Tensor | None, init: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Best-of-K plans for ``obs [n, obs_dim]`` in raw units, ``[n, H, D]``.

        ``init`` (normalized ``[n, H, D]``) warm-starts the sampler at ``warm_start``."""
        n, k = obs.shape[0], self.num_candidates
        obs_n = self._normalize_obs(obs).repeat_interleave(k, 0)
        goal_n = goal_full = None
        if goal is not None:
            full = torch.zeros(n, self.layout.observation_dim, dtype=obs.dtype, device=obs.device)
            full[:, : goal.shape[-1]] = goal
            goal_full = self._normalize_obs(full)
            goal_n = goal_full.repeat_interleave(k, 0)
        generator = None
        if exploration_type() in _DETERMINISTIC:
            generator = torch.Generator(device=obs.device).manual_seed(self.seed)
        out = self.model.sample(
            horizon=self.horizon,
            observation=obs_n,
            goal=goal_n,
            guide=self.guide,
            pre_guide=self.pre_guide,
            init=None if init is None else init.repeat_interleave(k, 0),
            start_step=None if init is None else self.warm_start,
            generator=generator,
            x0_hook=self.x0_hook,
            refine=self.refine,
            **self.sample_kwargs,
        )
        plans = out.trajectory.reshape(n, k, self.horizon, -1)
        if self.ranker is not None and k > 1:
            values = self.ranker(plans, goal_full, None if goal is None else goal.shape[-1])
            best = values.argmax(-1)
        elif self.return_predictor is not None and k > 1:
            with torch.no_grad():
                values = self.return_predictor(
                    plans, torch.zeros(n, k, dtype=torch.long, device=obs.device)
                )
            best = values.argmax(-1)
        else:
            best = torch.zeros(n, dtype=torch.long, device=obs.device)
        chosen = plans[torch.arange(n, device=obs.device), best]
        plan_obs, plan_act = self.layout.unpack(chosen)
        if self.observation_normalizer is not None:
            plan_obs = self.observation_normalizer.denormalize(plan_obs)
        if self.action_normalizer is not None:
            plan_act = self.action_normalizer.denormalize(plan_act)
        return self.layout.pack(plan_obs, plan_act)

    def _shifted(self, plans: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """Normalized ``plans`` advanced by their executed ``steps`` (the last state held)."""
        plans = self._normalized_plans(plans)
        steps = steps.clamp(0, self.horizon - 1)
        index = (torch.arange(self.horizon, device=plans.device)[None] + steps[:, None]).clamp_max(
            self.horizon - 1
        )
        return plans.gather(1, index[..., None].expand(-1, -1, plans.shape[-1]))

    def _state(self, tensordict: TensorDictBase, n: int, device) -> tuple[torch.Tensor, ...]:
        """``(plans [n, H, D], steps [n], progress [n])`` from the input (``steps = -1``: no plan)."""
        keys = self.state_keys
        plans = tensordict.get(keys["plan"], None)
        steps = tensordict.get(keys["step"], None)
        progress = tensordict.get(keys["progress"], None)
        if plans is None or steps is None:
            starts = tensordict.get("is_init", None)
            if self.replan_every != 1 and (starts is None or not bool(starts.all())):
                self._warn_once(
                    "state",
                    f"the input has no {keys['plan']} / {keys['step']} entries, so every call plans "
                    "anew; add env.append_transform(planner.make_tensordict_primer()) to execute "
                    f"plans over several steps (replan_every={self.replan_every})",
                )
            shape = (n, self.horizon, self.layout.transition_dim)
            return (
                torch.zeros(shape, device=device),
                torch.full((n,), -1, dtype=torch.long, device=device),
                torch.zeros(n, dtype=torch.long, device=device),
            )
        plans = plans.reshape(n, self.horizon, -1).to(device=device, dtype=torch.float32)
        steps = steps.reshape(n).to(device=device, dtype=torch.long)
        if progress is None:
            progress = torch.zeros(n, dtype=torch.long, device=device)
        return plans.clone(), steps, progress.reshape(n).to(device=device, dtype=torch.long)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.observation_key)
        batch, home = obs.shape[:-1], obs.device  # outputs go back to the input's device
        device = self.action_low.device
        obs = obs.reshape(-1, obs.shape[-1]).to(device=device, dtype=self.action_low.dtype)
        n = obs.shape[0]
        goal = None
        if self.goal_key is not None:
            goal = tensordict.get(self.goal_key).reshape(n, -1).to(obs)
        plans, steps, progress = self._state(tensordict, n, device)
        is_init = tensordict.get("is_init", None)
        if is_init is None:
            if bool((steps >= 0).any()):
                self._warn_once(
                    "is_init",
                    "the input has no 'is_init' entry: add TorchRL's InitTracker() to the env so "
                    "that a new episode always starts a new plan",
                )
            fresh = steps < 0
        else:
            fresh = (steps < 0) | is_init.reshape(n).to(device=device, dtype=torch.bool)
        need = fresh if self.replan_every is None else fresh | (steps >= self.replan_every)
        cold = need if self.warm_start is None else fresh
        for group in (need & cold, need & ~cold):
            if not bool(group.any()):
                continue
            rows = group.nonzero().squeeze(-1)
            init = None if bool(cold[rows].all()) else self._shifted(plans[rows], steps[rows])
            plans[rows] = self._plan(obs[rows], None if goal is None else goal[rows], init)
            steps[rows] = 0
            progress[rows] = 0
        action, progress = self.action_rule(obs, plans, steps, progress)
        next_steps = steps + 1
        finite = torch.isfinite(action).all(-1)
        if not bool(finite.all()):
            self.fallbacks += int((~finite).sum())
            warnings.warn(
                f"DADPPlanner: non-finite action for {int((~finite).sum())} env(s); emitting zeros instead",
                RuntimeWarning,
                stacklevel=2,
            )
            action = torch.where(finite[:, None], action, torch.zeros_like(action))
            next_steps[~finite] = -1  # replan next time
        action = torch.maximum(torch.minimum(action, self.action_high), self.action_low)
        plans = plans.reshape(*batch, self.horizon, -1).to(home)
        tensordict.set(self.action_key, action.reshape(*batch, -1).to(home))
        tensordict.set(self.plan_key, plans)
        tensordict.set(self.step_key, steps.reshape(*batch, 1).to(home))
        keys = self.state_keys
        tensordict.set(_next(keys["plan"]), plans)
        tensordict.set(_next(keys["step"]), next_steps.reshape(*batch, 1).to(home))
        tensordict.set(_next(keys["progress"]), progress.reshape(*batch, 1).to(home))
        return tensordict


def _next(key: NestedKey) -> tuple:
    return ("next", *((key,) if isinstance(key, str) else key))


@dataclasses.dataclass
class PlannerSpec:
    """Everything besides the trained networks that makes a :class:`DADPPlanner`: a run's planner.

    The DADP app writes it next to its checkpoints (``checkpoints/planner.json``);
    :func:`torchrl_dadp.load_planner` reads it back, so the planner it returns is the one the
    app evaluated. Guidance: ``alpha`` (α), ``lam`` (λ), ``beta`` (β, or ``beta_forward`` /
    ``beta_inverse`` per variant), Eq. 18–19.

    Alignment options beyond Eq. 19, used by the aligned variants only (``"diffuser"`` stays the
    paper's ablation, with the same sampler and action rule): the guide's ``schedule``,
    ``gate_steps``, ``max_variance``, ``guide_target`` (its ``target``), ``n_guide_steps`` and
    ``final_step`` (:class:`~torchrl_dadp.modules.DADPGuide`); ``rollout`` (``"actions"`` or
    ``"track"``) with ``rollout_steps`` / ``rollout_mix`` (:class:`~torchrl_dadp.modules.ModelRollout`);
    ``projection_steps`` > 0 with ``projection_lr``, ``projection_beta`` (the weight of the
    variant's E), ``projection_proximity`` and ``projection_hold`` (``"positions"``: the planned
    positions held) (:class:`~torchrl_dadp.modules.ConsistencyProjection`); ``ranking``
    (``"return"``: J; ``"rollout"``: :class:`~torchrl_dadp.modules.RolloutRanker`).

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
        normalizers: dict,
        *,
        return_predictor=None,
        vaes: dict | None = None,
        action_spec=None,
    ) -> DADPPlanner:
        """The planner of ``variant`` (``"diffuser"``, ``"dadp-f"``, ...) over the trained parts.

        ``normalizers``: ``{"observation": ..., "action": ...}``; ``vaes``: ``{"forward": ...,
        "inverse": ...}`` (the variants that need one); ``return_predictor`` ranks candidates
        (without it one plan is sampled)."""
        from torchrl_dadp.modules.guidance import DynamicsEnergy, make_guide

        layout = diffusion_model.layout
        dtype = None if self.energy_dtype is None else getattr(torch, self.energy_dtype)
        energies = {k: DynamicsEnergy(v, layout, dtype=dtype) for k, v in (vaes or {}).items()}
        options = self._alignment(variant, layout, vaes or {}, energies, normalizers, action_spec)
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
        return DADPPlanner(
            diffusion_model,
            horizon=self.horizon,
            guide=guide,
            pre_guide=pre_guide,
            return_predictor=return_predictor,
            num_candidates=self.num_candidates if return_predictor is not None else 1,
            replan_every=self.replan_every,
            action_mode=self.action_mode,
            follow_gains=self.follow_gains,
            lookahead=self.lookahead,
            inverse_vae=(vaes or {}).get("inverse") if self.action_mode == "inverse" else None,
            inverse_index=self.inverse_index,
            x0_hook=options["x0_hook"],
            refine=options["refine"],
            ranker=options["ranker"],
            warm_start=self.warm_start,
            observation_normalizer=normalizers.get("observation"),
            action_normalizer=normalizers.get("action"),
            goal_key=self.goal_key,
            action_spec=action_spec,
            sampler=self.sampler,
            num_sample_steps=self.num_sample_steps,
            eta=self.eta,
            seed=self.seed,
        )

    def _alignment(self, variant, layout, vaes, energies, normalizers, action_spec) -> dict:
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
        }
        out = {"guide": None, "x0_hook": None, "refine": None, "ranker": None}
        if variant in ("diffuser", "diffuser-value"):
            return out
        out["guide"] = guide
        low, high = _normalized_action_bounds(layout, normalizers.get("action"), action_spec)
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


def _normalized_action_bounds(layout, action_normalizer, action_spec):
    """The env's action bounds (``[-1, 1]`` without a spec) in the planner's normalized units."""
    if action_spec is not None:
        low, high = action_spec.space.low, action_spec.space.high
    else:
        low, high = -1.0, 1.0
    low = torch.as_tensor(low, dtype=torch.float32).expand(layout.action_dim).clone()
    high = torch.as_tensor(high, dtype=torch.float32).expand(layout.action_dim).clone()
    if action_normalizer is not None:
        low, high = action_normalizer.normalize(low), action_normalizer.normalize(high)
    return torch.minimum(low, high), torch.maximum(low, high)
