"""The DADP planner: Algorithm 1 as a TorchRL policy (a ``TensorDictModuleBase``).

At a replanning step the planner normalizes the current observation (and the
goal, when the task has one), samples ``num_candidates`` trajectories with
the guided reverse diffusion (constraints s_0 = current state, s_T = goal;
Eq. 20), ranks them by the return predictor J when there is one (Diffuser's
``sort_by_values``), keeps the best, and un-normalizes it. Between
replanning steps it executes the stored plan open loop (``replan_every = k``,
the paper's §4.4); ``replan_every = 1`` is closed-loop control. Plans are
kept per environment of a batch and dropped at episode starts (``is_init``).

Action modes:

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

Actions are clamped to the action bounds; a non-finite action (a diverged
model) is replaced by zeros with a warning and counted in ``fallbacks``.
"""

from __future__ import annotations

import warnings
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion

__all__ = ["DADPPlanner"]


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
        action_mode (str): ``"plan"``, ``"track"`` or ``"follow"``. Defaults to ``"plan"``.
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
        action_low, action_high: action bounds (floats or tensors). Default to ``-1`` and ``1``.
        action_spec: a TorchRL bounded spec (e.g. ``env.action_spec``); its bounds replace the two above.
        sampler, num_sample_steps, eta: forwarded to :meth:`TrajectoryDiffusion.sample`.
        observation_key, action_key, plan_key: TensorDict keys.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl_dadp.modules import TemporalUnet, TransitionLayout
        >>> model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4)
        >>> planner = DADPPlanner(model, horizon=8, num_candidates=4)
        >>> td = planner(TensorDict({"observation": torch.zeros(3, 4)}, [3]))
        >>> td["action"].shape, td["planner", "trajectory"].shape
        (torch.Size([3, 2]), torch.Size([3, 8, 6]))
    """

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
        action_mode: Literal["plan", "track", "follow"] = "plan",
        follow_gains: tuple[float, float] = (10.0, 1.0),
        lookahead: float = 0.25,
        warm_start: int | None = None,
        observation_normalizer=None,
        action_normalizer=None,
        goal_key: NestedKey | None = None,
        action_low: float | torch.Tensor = -1.0,
        action_high: float | torch.Tensor = 1.0,
        action_spec=None,
        sampler: Literal["ddpm", "ddim"] = "ddpm",
        num_sample_steps: int | None = None,
        eta: float = 0.0,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        plan_key: NestedKey = ("planner", "trajectory"),
    ):
        super().__init__()
        if num_candidates < 1 or (replan_every is not None and replan_every < 1):
            raise ValueError(
                f"num_candidates and replan_every must be >= 1, got {num_candidates}, {replan_every}"
            )
        if action_mode not in ("plan", "track", "follow"):
            raise ValueError(
                f"action_mode must be 'plan', 'track' or 'follow', got {action_mode!r}"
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
        if action_mode != "plan" and layout.observation_dim < 2 * layout.action_dim:
            raise ValueError(
                f"action_mode={action_mode!r} needs observations (position, velocity) of 2 * action_dim entries"
            )
        self.model = diffusion_model
        self.layout = layout
        self.horizon = horizon
        self.guide = guide
        self.pre_guide = pre_guide
        self.return_predictor = return_predictor
        self.num_candidates = num_candidates
        self.replan_every = replan_every
        self.action_mode = action_mode
        self.follow_gains = tuple(float(g) for g in follow_gains)
        self.lookahead = float(lookahead)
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
        self.observation_key, self.action_key, self.plan_key = observation_key, action_key, plan_key
        self.in_keys = [observation_key, "is_init"] + ([goal_key] if goal_key is not None else [])
        self.out_keys = [action_key, plan_key, ("planner", "step")]
        self.fallbacks = 0
        self.reset()

    def reset(self) -> None:
        """Forget every stored plan."""
        self._plans: torch.Tensor | None = None  # raw units [N, H, D]
        self._steps: torch.Tensor | None = None  # steps executed from each plan [N]
        self._progress: torch.Tensor | None = None  # "follow": plan index reached [N]
        self._normalized: torch.Tensor | None = None  # the plans as sampled [N, H, D]

    # ------------------------------------------------------------------

    def _normalize_obs(self, x):
        return (
            x if self.observation_normalizer is None else self.observation_normalizer.normalize(x)
        )

    def _plan(
        self, obs: torch.Tensor, goal: torch.Tensor | None, init: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Best-of-K plans for ``obs [n, obs_dim]``: ``(raw, normalized)``, each ``[n, H, D]``.

        ``init`` (normalized ``[n, H, D]``) warm-starts the sampler at ``warm_start``."""
        n, k = obs.shape[0], self.num_candidates
        obs_n = self._normalize_obs(obs).repeat_interleave(k, 0)
        goal_n = None
        if goal is not None:
            full = torch.zeros(n, self.layout.observation_dim, dtype=obs.dtype, device=obs.device)
            full[:, : goal.shape[-1]] = goal
            goal_n = self._normalize_obs(full).repeat_interleave(k, 0)
        out = self.model.sample(
            horizon=self.horizon,
            observation=obs_n,
            goal=goal_n,
            guide=self.guide,
            pre_guide=self.pre_guide,
            init=None if init is None else init.repeat_interleave(k, 0),
            start_step=None if init is None else self.warm_start,
            **self.sample_kwargs,
        )
        plans = out.trajectory.reshape(n, k, self.horizon, -1)
        if self.return_predictor is not None and k > 1:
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
        return self.layout.pack(plan_obs, plan_act), chosen

    def _shifted(self, rows: torch.Tensor) -> torch.Tensor:
        """The stored normalized plans of ``rows``, advanced by their executed steps (last state held)."""
        plans, steps = self._normalized[rows], self._steps[rows].clamp_max(self.horizon - 1)
        index = (torch.arange(self.horizon, device=plans.device)[None] + steps[:, None]).clamp_max(
            self.horizon - 1
        )
        return plans.gather(1, index[..., None].expand(-1, -1, plans.shape[-1]))

    def _action(self, obs: torch.Tensor, plans: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        n = obs.shape[0]
        idx = torch.arange(n, device=obs.device)
        plan_obs, plan_act = self.layout.unpack(plans)
        if self.action_mode == "plan":
            return plan_act[idx, steps.clamp_max(self.horizon - 1)]
        a = self.layout.action_dim
        if self.action_mode == "follow":
            return self._follow(obs, plan_obs[..., :a])
        nxt = steps + 1
        target = plan_obs[idx, nxt.clamp_max(self.horizon - 1)].clone()
        target[nxt >= self.horizon, a : 2 * a] = 0.0  # past the plan: hold the last position
        return (target[:, :a] - obs[:, :a]) + (target[:, a : 2 * a] - obs[:, a : 2 * a])

    def _follow(self, obs: torch.Tensor, path: torch.Tensor) -> torch.Tensor:
        """PD control towards the point ``lookahead`` ahead on the planned path ``[n, H, a]``."""
        a = path.shape[-1]
        pos, vel = obs[:, :a], obs[:, a : 2 * a]
        index = torch.arange(self.horizon, device=obs.device)
        behind = index[None] < self._progress[:, None]
        dist = (path - pos[:, None]).norm(dim=-1)
        nearest = dist.masked_fill(behind, float("inf")).argmin(-1)
        self._progress = torch.maximum(self._progress, nearest)
        ahead = (index[None] > self._progress[:, None]) & (dist >= self.lookahead)
        # first qualifying point, else the plan's end
        first = torch.where(
            ahead, index[None], torch.full_like(dist, self.horizon, dtype=torch.long)
        )
        target_index = first.min(-1).values.clamp_max(self.horizon - 1)
        target = path[torch.arange(obs.shape[0], device=obs.device), target_index]
        kp, kd = self.follow_gains
        return kp * (target - pos) - kd * vel

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.observation_key)
        batch = obs.shape[:-1]
        obs = obs.reshape(-1, obs.shape[-1]).to(self.action_low.dtype)
        n = obs.shape[0]
        goal = None
        if self.goal_key is not None:
            goal = tensordict.get(self.goal_key).reshape(n, -1).to(obs.dtype)
        if self._plans is None or self._plans.shape[0] != n:
            self._plans = torch.zeros(
                n, self.horizon, self.layout.transition_dim, device=obs.device
            )
            self._steps = torch.full((n,), self.horizon, dtype=torch.long, device=obs.device)
            self._progress = torch.zeros(n, dtype=torch.long, device=obs.device)
            self._normalized = torch.zeros_like(self._plans)
            need = torch.ones(n, dtype=torch.bool, device=obs.device)
            cold = need.clone()
        elif self.replan_every is None:
            need = torch.zeros(n, dtype=torch.bool, device=obs.device)
            cold = need.clone()
        else:
            need = self._steps >= self.replan_every
            cold = torch.zeros(n, dtype=torch.bool, device=obs.device)
        is_init = tensordict.get("is_init", None)
        if is_init is not None:
            is_init = is_init.reshape(n).to(torch.bool)
            need, cold = need | is_init, cold | is_init
        if self.warm_start is None:
            cold = need
        for group in (need & cold, need & ~cold):
            if not bool(group.any()):
                continue
            rows = group.nonzero().squeeze(-1)
            init = None if bool(cold[rows].all()) else self._shifted(rows)
            raw, normalized = self._plan(obs[rows], None if goal is None else goal[rows], init)
            self._plans[rows], self._normalized[rows] = raw, normalized
            self._steps[rows] = 0
            self._progress[rows] = 0
        action = self._action(obs, self._plans, self._steps)
        finite = torch.isfinite(action).all(-1)
        if not bool(finite.all()):
            self.fallbacks += int((~finite).sum())
            warnings.warn(
                f"DADPPlanner: non-finite action for {int((~finite).sum())} env(s); emitting zeros instead",
                RuntimeWarning,
                stacklevel=2,
            )
            action = torch.where(finite[:, None], action, torch.zeros_like(action))
            self._steps[~finite] = self.horizon  # replan next time
        action = torch.maximum(torch.minimum(action, self.action_high), self.action_low)
        tensordict.set(self.action_key, action.reshape(*batch, -1))
        tensordict.set(self.plan_key, self._plans.reshape(*batch, self.horizon, -1).clone())
        tensordict.set(("planner", "step"), self._steps.reshape(*batch, 1).clone())
        self._steps = self._steps + 1
        return tensordict
