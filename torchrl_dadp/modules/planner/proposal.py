"""The planning call of Algorithm 1: states in, one ranked plan per state out (tensors only).

:class:`PlanProposal` normalizes the current states (and goals), samples ``num_candidates``
trajectories with the guided reverse diffusion (s_0 = current state, s_T = goal inpainted;
Eq. 18–20), ranks them by the return predictor J (Diffuser's ``sort_by_values``) or by a
``ranker``, keeps the best and un-normalizes it. It also gives the warm start of replanning:
the previous plan shifted by the steps executed since (:meth:`PlanProposal.shift`), which the
sampler noises to ``warm_start`` and denoises from there.
:class:`~torchrl_dadp.modules.DADPPlanner` executes its plans in an env.
"""

from __future__ import annotations

import torch
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_dadp.modules.defaults import PLANNER
from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion
from torchrl_dadp.normalization import as_normalization

__all__ = ["PlanProposal"]

_DETERMINISTIC = (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN)


class PlanProposal(nn.Module):
    """``(observation [n, obs_dim], goal [n, g] or None) -> plans [n, H, D]``, raw units.

    Args:
        diffusion_model (TrajectoryDiffusion): the trained model (use its EMA weights).

    Keyword Args:
        horizon (int): plan length H.
        guide: a :class:`~torchrl_dadp.modules.DADPGuide` (or ``None``: unguided).
        pre_guide: Diffuser's :class:`~torchrl_dadp.modules.DiffuserValueGuide` (or ``None``).
        return_predictor: J, to rank candidates.
        ranker: ranks the candidates instead of J, ``ranker(plans [n, K, H, D], goal, goal_dims)``
            on normalized plans (e.g. :class:`~torchrl_dadp.modules.RolloutRanker`).
        num_candidates (int): plans sampled per state when J or a ranker ranks them (one is
            sampled otherwise: nothing would choose among them). Defaults to ``1``.
        x0_hook, refine: :func:`~torchrl_dadp.modules.sample_loop`'s feasibility options
            (e.g. :class:`~torchrl_dadp.modules.ModelRollout`,
            :class:`~torchrl_dadp.modules.ConsistencyProjection`).
        warm_start (int, optional): the diffusion step a warm-started plan is noised to
            (``warm_start + 1`` of the N steps instead of N). ``None``: every plan from noise.
        normalization (Normalization): the normalization the model was trained with (a
            :class:`~torchrl_dadp.normalization.Normalization`, a ``{field: normalizer}`` mapping,
            or ``None``: raw units).
        sampler, num_sample_steps, eta: forwarded to :meth:`TrajectoryDiffusion.sample`.
        seed (int): the noise seed under deterministic exploration types (TorchRL's
            ``DETERMINISTIC``, ``MODE``, ``MEAN``): the same states give the same plans. Under
            ``RANDOM`` (or none set) plans draw from the global RNG.
        goal_speed (float, optional): goal-aware replanning (an option beside the paper's goal
            at s_{H−1}): the goal is inpainted at the index its distance needs,
            ``min(H−1, ceil(‖g − p‖ / goal_speed))`` (``goal_speed``: raw position units per env
            step, e.g. the data's mean step length) and held there to the plan's end, so that a
            plan asked for near the goal reaches it and stays, instead of a window that would
            leave and come back. ``None`` (default): s_{H−1}.
        goal_hold (float, optional): within this distance of the goal the goal is inpainted
            from s_1 on (the plan holds at the goal); ``None`` (default): never.
        goal_arrival (float, optional): the steps to go read from the plan itself: a
            warm-started replan takes the previous plan's first index within this distance of the
            goal (its arrival, along the path the model planned, around walls, where
            ``goal_speed`` reads the straight line) less the index of its point nearest the agent
            now (so an agent that lags behind its plan is given the steps it still needs), and
            inpaints the goal there, held after it. A plan from noise, or a previous plan that
            never arrives, falls back to ``goal_speed`` (or s_{H−1}). ``None`` (default): never.
            The position is the first ``action_dim`` observation entries (Maze2D's (x, y), as the
            ``"track"`` / ``"follow"`` rules read it).

    Goals (``desired_goal`` of Maze2D) are padded with zeros to ``observation_dim`` (Diffuser's
    ``(x, y, 0, 0)``) before normalization.

    Examples:
        >>> from torchrl_dadp.modules import TemporalUnet, TransitionLayout
        >>> model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4)
        >>> PlanProposal(model, horizon=8)(torch.zeros(3, 4)).shape
        torch.Size([3, 8, 6])
    """

    def __init__(
        self,
        diffusion_model: TrajectoryDiffusion,
        *,
        horizon: int,
        guide=None,
        pre_guide=None,
        return_predictor=None,
        ranker=None,
        num_candidates: int = PLANNER.num_candidates,
        x0_hook=None,
        refine=None,
        warm_start: int | None = None,
        normalization=None,
        sampler: str = PLANNER.sampler,
        num_sample_steps: int | None = None,
        eta: float = PLANNER.eta,
        seed: int = PLANNER.seed,
        goal_speed: float | None = None,
        goal_hold: float | None = None,
        goal_arrival: float | None = None,
    ):
        super().__init__()
        if num_candidates < 1:
            raise ValueError(f"num_candidates must be >= 1, got {num_candidates}")
        distances = {"goal_speed": goal_speed, "goal_hold": goal_hold, "goal_arrival": goal_arrival}
        for name, value in distances.items():
            if value is not None and not (float(value) > 0 and float(value) < float("inf")):
                raise ValueError(f"{name} must be a positive distance or None, got {value!r}")
        self.goal_speed = None if goal_speed is None else float(goal_speed)
        self.goal_hold = None if goal_hold is None else float(goal_hold)
        self.goal_arrival = None if goal_arrival is None else float(goal_arrival)
        n_train = diffusion_model.process.num_steps
        if goal_arrival is not None and warm_start is None:
            raise ValueError(
                "goal_arrival reads the previous plan of a warm-started replan: set warm_start too"
            )
        if warm_start is not None and not 0 <= warm_start < n_train:
            raise ValueError(
                f"warm_start must be a diffusion step in [0, {n_train}), got {warm_start}"
            )
        denoiser_check = getattr(diffusion_model.denoiser, "check_horizon", None)
        if denoiser_check is not None:
            denoiser_check(horizon)
        self.model, self.layout, self.horizon = diffusion_model, diffusion_model.layout, horizon
        self.guide, self.pre_guide = guide, pre_guide
        self.return_predictor, self.ranker = return_predictor, ranker
        ranked = return_predictor is not None or ranker is not None
        self.num_candidates = num_candidates if ranked else 1
        self.x0_hook, self.refine, self.warm_start = x0_hook, refine, warm_start
        self.normalization = as_normalization(normalization)
        self.sample_kwargs = {"sampler": sampler, "num_sample_steps": num_sample_steps, "eta": eta}
        self.seed = int(seed)

    def normalize_observation(self, x: torch.Tensor) -> torch.Tensor:
        """Raw observations in the diffusion model's units (its normalization)."""
        return self.normalization.normalize("observation", x)

    def normalize_plans(self, plans: torch.Tensor) -> torch.Tensor:
        """Raw plans ``[..., H, D]`` in the model's normalized units."""
        return self.normalization.normalize_plans(plans, self.layout)

    def denormalize_plans(self, plans: torch.Tensor) -> torch.Tensor:
        """Plans ``[..., H, transition_dim]`` from the model's units back to raw units."""
        return self.normalization.denormalize_plans(plans, self.layout)

    def goal_index(
        self,
        observation: torch.Tensor,
        goal: torch.Tensor,
        previous: torch.Tensor | None = None,
    ) -> torch.Tensor | None:
        """Where each row's goal is inpainted (``[n]``, in ``[1, H−1]``) under ``goal_speed`` /
        ``goal_arrival`` / ``goal_hold``; ``None`` without any (the paper's s_{H−1} for every row).
        ``previous`` (raw ``[n, H, D]``): the previous plans ``goal_arrival`` reads.

        Examples:
            >>> from torchrl_dadp.modules import TemporalUnet, TransitionLayout
            >>> model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4)
            >>> p = PlanProposal(model, horizon=8, goal_speed=0.1, goal_hold=0.15)
            >>> obs = torch.tensor([[0.0, 0, 0, 0], [0.0, 0, 0, 0], [0.0, 0, 0, 0]])
            >>> p.goal_index(obs, torch.tensor([[0.1, 0], [0.32, 0], [5.0, 0]])).tolist()
            [1, 4, 7]
        """
        if self.goal_speed is None and self.goal_hold is None and self.goal_arrival is None:
            return None
        a = min(self.layout.action_dim, goal.shape[-1])
        distance = (goal[:, :a] - observation[:, :a]).norm(dim=-1)
        last = self.horizon - 1
        index = torch.full_like(distance, last, dtype=torch.long)
        if self.goal_speed is not None:
            index = (distance / self.goal_speed).ceil().clamp(1, last).long()
        if self.goal_arrival is not None and previous is not None:
            start = self.layout.observation_slice.start
            path = previous[:, :, start : start + a]  # [n, H, a]
            near = (path - goal[:, None, :a]).norm(dim=-1) < self.goal_arrival
            arrival = near.to(torch.uint8).argmax(-1)  # the first index within reach
            steps = torch.arange(self.horizon, device=path.device)
            here = (path - observation[:, None, :a]).norm(dim=-1)  # the agent's place on it
            here = here.masked_fill(steps[None] > arrival[:, None], float("inf"))
            remaining = (arrival - here.argmin(-1)).clamp(1, last)
            index = torch.where(near.any(-1), remaining, index)
        if self.goal_hold is not None:
            index = torch.where(distance < self.goal_hold, torch.ones_like(index), index)
        return index

    def shift(self, plans: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """Raw ``plans [n, H, D]`` advanced by their executed ``steps [n]`` (the last state held),
        normalized: the ``init`` of a warm-started plan."""
        plans = self.normalize_plans(plans)
        steps = steps.clamp(0, self.horizon - 1)
        index = (torch.arange(self.horizon, device=plans.device)[None] + steps[:, None]).clamp_max(
            self.horizon - 1
        )
        return plans.gather(1, index[..., None].expand(-1, -1, plans.shape[-1]))

    def forward(
        self,
        observation: torch.Tensor,
        goal: torch.Tensor | None = None,
        init: torch.Tensor | None = None,
        previous: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Best-of-K plans from ``observation [n, obs_dim]`` (and ``goal [n, g]``), raw ``[n, H, D]``.

        ``init`` (normalized ``[n, H, D]``, :meth:`shift`) warm-starts the sampler at ``warm_start``;
        ``previous`` (raw ``[n, H, D]``, the plans being replaced) is what ``goal_arrival`` reads."""
        n, k = observation.shape[0], self.num_candidates
        state_n = self.normalize_observation(observation)
        obs_n = state_n.repeat_interleave(k, 0)
        goal_n = goal_full = goal_index = None
        if goal is not None:
            full = torch.zeros(
                n, self.layout.observation_dim, dtype=observation.dtype, device=observation.device
            )
            full[:, : goal.shape[-1]] = goal
            goal_full = self.normalize_observation(full)
            goal_n = goal_full.repeat_interleave(k, 0)
            goal_index = self.goal_index(observation, goal, previous)
            if goal_index is not None:
                goal_index = goal_index.repeat_interleave(k, 0)
        generator = None
        if exploration_type() in _DETERMINISTIC:
            generator = torch.Generator(device=observation.device).manual_seed(self.seed)
        out = self.model.sample(
            horizon=self.horizon,
            observation=obs_n,
            goal=goal_n,
            goal_index=goal_index,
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
        best = torch.zeros(n, dtype=torch.long, device=observation.device)
        if k > 1 and self.ranker is not None:
            best = self.ranker(plans, goal_full, None if goal is None else goal.shape[-1]).argmax(
                -1
            )
        elif k > 1:
            with torch.no_grad():
                level = torch.zeros(n, k, dtype=torch.long, device=observation.device)
                best = self.return_predictor(plans, level).argmax(-1)
        chosen = plans[torch.arange(n, device=observation.device), best]
        plans = self.denormalize_plans(chosen)
        index = None if goal_index is None else goal_index[::k]
        return self._keep_conditions(plans, observation, goal, state_n, goal_full, index)

    def _keep_conditions(self, plans, observation, goal, state_n, goal_n, goal_index=None):
        """The plan's s_0 (and goal) are the agent's, in raw units, also outside the data's range.

        A ``limits`` normalizer clamps to its fitted range when it de-normalizes (Diffuser's
        ``unnormalize``), so a state beyond the data's range would come back as another s_0 than
        the agent's. Entries the normalizer would clamp are put back from the input; every other
        entry is left as it is (bit for bit)."""
        norm = self.normalization.get("observation")
        if not getattr(norm, "clip", False):
            return plans
        obs = self.layout.observation_slice
        outside = state_n.abs() > 1
        plans[:, 0, obs] = torch.where(outside, observation.to(plans.dtype), plans[:, 0, obs])
        if goal is not None:
            g = goal.shape[-1]
            outside = goal_n[:, None, :g].abs() > 1
            start = obs.start
            steps = torch.arange(self.horizon, device=plans.device)
            held = steps == self.horizon - 1 if goal_index is None else steps >= goal_index[:, None]
            outside = outside & held.reshape(-1, self.horizon)[..., None]
            part = plans[:, :, start : start + g]
            plans[:, :, start : start + g] = torch.where(
                outside, goal.to(plans.dtype)[:, None], part
            )
        return plans
