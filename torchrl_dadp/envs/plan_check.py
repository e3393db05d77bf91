"""A simulator check of plans: how physically consistent are the plans a planner makes?

E_eval (Eq. 9, :func:`~torchrl_dadp.envs.plan_inconsistency`) compares a plan with
the states the agent reached, so it mixes plan quality with how the plan was
executed. This module checks every plan on its own, against the true dynamics:

* **True dynamics inconsistency** (the simulator's version of Eqs. 16 / 9): for each
  planned transition ``(s_t, a_t, s_{t+1})`` the simulator is set to ``s_t``, steps
  with ``a_t``, and the reached state ``ŝ_{t+1}`` is compared with the planned
  ``s_{t+1}``: ``‖ŝ_{t+1} − s_{t+1}‖²`` in raw units and in the planner's
  normalized units (the space of the VAEs' E). A plan the simulator could have
  produced scores ≈ 0.
* **Mazes**: the share of planned positions inside a wall, and of planned segments
  ``s_t → s_{t+1}`` that cross one (checked at points along the segment).
* **Episodes** (from the steps the policy saw): success rate and mean time to the
  goal (the first step whose state is a success).

:class:`PlanRecorder` collects the plans and the episode outcomes from a planner
while any evaluation (``env.rollout``, TorchRL's ``Evaluator``) runs it;
:func:`check_plans` scores the plans with a simulator (:class:`MazeSimulator`,
:class:`LocomotionSimulator`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_dadp.normalization import as_normalization

__all__ = [
    "PlanRecorder",
    "MazeSimulator",
    "LocomotionSimulator",
    "make_simulator",
    "check_plans",
]


class PlanRecorder:
    """Collects a planner's plans and the episodes' outcomes while it is evaluated (a forward hook).

    Used as a context manager around an evaluation::

        with PlanRecorder(planner) as record:
            evaluate_policy(env, planner, ...)
        record.plans            # [P, H, D] every plan made (raw units), in order
        record.episodes         # [{"success": bool | None, "time_to_goal": int | None, "steps": int}]

    A plan is recorded at the step where the planner made it (``step_key == 0``). An episode
    starts at ``is_init``; its success is read from ``success_key`` of the steps the policy saw
    (a state within the goal radius), so ``time_to_goal`` is the index of the first such step;
    without that entry (locomotion) ``success`` is ``None``.
    """

    def __init__(
        self,
        planner,
        *,
        plan_key: NestedKey = ("planner", "trajectory"),
        step_key: NestedKey = ("planner", "step"),
        success_key: NestedKey = "success",
    ):
        self.planner = planner
        self.plan_key, self.step_key, self.success_key = plan_key, step_key, success_key
        self._plans: list[torch.Tensor] = []
        self.episodes: list[dict] = []
        self._open: dict[int, dict] = {}  # env row -> the episode it is in
        self._handle = None

    def __enter__(self) -> PlanRecorder:
        self._handle = self.planner.register_forward_hook(self._hook)
        return self

    def __exit__(self, *exc) -> None:
        self._handle.remove()
        self._handle = None
        self._close_all()

    def _close_all(self) -> None:
        for episode in self._open.values():
            self.episodes.append(episode)
        self._open = {}

    def _hook(self, module, args, output: TensorDictBase) -> None:
        td = output
        plans = td.get(self.plan_key)
        steps = td.get(self.step_key).reshape(-1)
        plans = plans.reshape(-1, *plans.shape[-2:])
        n = steps.shape[0]
        is_init = td.get("is_init", None)
        is_init = torch.zeros(n, dtype=torch.bool) if is_init is None else is_init.reshape(n).bool()
        success = td.get(self.success_key, None)
        success = None if success is None else success.reshape(n).bool()
        new = (steps == 0).nonzero().reshape(-1)
        if new.numel():
            self._plans.append(plans[new].detach().cpu().clone())
        for row in range(n):
            if bool(is_init[row]) or row not in self._open:
                if row in self._open:
                    self.episodes.append(self._open[row])
                # no success entry (locomotion): success is unknown, not False
                known = False if success is not None else None
                self._open[row] = {"success": known, "time_to_goal": None, "steps": 0}
            episode = self._open[row]
            if success is not None and bool(success[row]) and not episode["success"]:
                episode["success"], episode["time_to_goal"] = True, episode["steps"]
            episode["steps"] += 1

    @property
    def plans(self) -> torch.Tensor:
        """Every recorded plan, ``[P, H, D]`` (raw units)."""
        if not self._plans:
            raise ValueError("PlanRecorder: no plan was recorded (did the planner run inside it?)")
        return torch.cat(self._plans)


class MazeSimulator:
    """PointMaze's point mass set to any planned state: ``step(s, a) → s'`` (x, y, vx, vy).

    The step is the env's own (``PointEnv.step``: the action clipped to [−1, 1], the
    velocity to [−5, 5], one MuJoCo step), so a state the env reached from ``s`` with
    ``a`` is reproduced exactly.
    """

    def __init__(self, maze: str):
        from torchrl_dadp.envs.maze2d import Maze2DTask, maze_spec

        self.spec = maze_spec(maze)
        self._env = Maze2DTask(self.spec)
        self._env.reset(seed=0)

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The next observation from ``state`` under ``action`` (the true dynamics, one step)."""
        point = self._env.point_env
        point.set_state(np.asarray(state[:2], np.float64), np.asarray(state[2:4], np.float64))
        obs, *_ = point.step(np.asarray(action, np.float64))
        return np.asarray(obs, np.float64)[:4]

    def close(self) -> None:
        """Close the simulator's env."""
        self._env.close()


class LocomotionSimulator:
    """A Gymnasium MuJoCo env (Hopper, Walker2d, HalfCheetah v5) set to a planned observation.

    The observation of these envs is ``(qpos[1:], qvel)`` (the x position excluded); the
    simulator puts x = 0, which none of their dynamics depends on, then takes the env's
    own step. (Hopper and Walker2d clip the observed velocity to ±10; a planned state
    beyond that is simulated as given.)
    """

    def __init__(self, env_id: str):
        import gymnasium as gym

        self._env = gym.make(env_id).unwrapped
        if not getattr(self._env, "_exclude_current_positions_from_observation", False):
            raise ValueError(f"{env_id}: expected observations without the x position")
        self._env.reset(seed=0)
        self.nq = self._env.model.nq

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The next observation from ``state`` under ``action`` (the true dynamics, one step)."""
        state = np.asarray(state, np.float64)
        qpos = np.concatenate([[0.0], state[: self.nq - 1]])
        self._env.set_state(qpos, state[self.nq - 1 :])
        obs, *_ = self._env.step(np.asarray(action, np.float64))
        return np.asarray(obs, np.float64)

    def close(self) -> None:
        """Close the simulator's env."""
        self._env.close()


def make_simulator(kind: str, name: str):
    """The simulator of an :class:`~torchrl_dadp.envs.EvalTask`'s ``(kind, name)``; ``None`` for
    a user's own env (``gym``, ``custom``): its plans cannot be replayed from a state."""
    if kind == "maze2d":
        return MazeSimulator(name)
    if kind == "locomotion":
        return LocomotionSimulator(name)
    if kind in ("gym", "custom"):
        return None
    raise ValueError(f"kind must be 'maze2d', 'locomotion', 'gym' or 'custom', got {kind!r}")


def _segment_crosses_wall(spec, a: np.ndarray, b: np.ndarray, points: int) -> np.ndarray:
    """``[n]``: some point of the segment a → b (endpoints excluded) lies in a wall."""
    f = np.linspace(0.0, 1.0, points + 2)[1:-1]
    along = a[:, None, :] + f[None, :, None] * (b - a)[:, None, :]
    return spec.in_wall(along).any(-1)


def check_plans(
    plans: torch.Tensor,
    simulator,
    layout,
    *,
    normalization=None,
    energies: Mapping[str, torch.nn.Module] | None = None,
    episodes: list[dict] | None = None,
    segment_points: int = 8,
) -> dict[str, float]:
    """Score plans ``[P, H, D]`` (raw units) against the true dynamics (module docstring).

    Args:
        plans: plans as the planner executes them (raw units, packed by ``layout``).
        simulator: :class:`MazeSimulator` or :class:`LocomotionSimulator` (anything with
            ``step(state, action) -> next state``).
        layout: the :class:`~torchrl_dadp.modules.TransitionLayout`.

    Keyword Args:
        normalization (Normalization): the planner's (``planner.normalization``); gives the
            normalized-unit inconsistency and the space of the VAEs (``None``: raw units).
        energies: ``{"forward": DynamicsEnergy, "inverse": ...}``: E of the same plans under the
            VAEs (normalized units, Eqs. 16–17), for comparison with the simulator's.
        episodes: ``PlanRecorder.episodes``, for the success rate and time to the goal.
        segment_points: points per planned segment checked for walls (mazes).

    Returns:
        ``plans`` (the finite ones, which are checked), ``non_finite_plans`` (left out),
        ``transitions``; ``sim_mse_raw`` / ``sim_mse_normalized`` (mean squared error
        per planned transition, summed over the state's entries); ``sim_e_raw`` /
        ``sim_e_normalized`` (its sum over a plan's transitions, mean over plans: the simulator's
        E); ``sim_e_first_normalized`` / ``sim_e_last_normalized`` (the part of it in the first
        transition s_0 → s_1 and in the last, into the inpainted goal);
        ``vae_e_<kind>`` (mean E under each VAE); for mazes ``wall_state_share`` and
        ``wall_crossing_share``; with ``episodes``, ``success_rate`` and ``mean_time_to_goal``
        (NaN when no episode reached the goal).
    """
    plans = plans.detach().to("cpu", torch.float64)
    finite = torch.isfinite(plans).flatten(1).all(-1)
    non_finite = int((~finite).sum())
    plans = plans[finite]  # a diverged plan is counted, never fed to the simulator
    if plans.shape[0] == 0:
        raise ValueError(f"check_plans: all {non_finite} plans hold non-finite values")
    obs, act = layout.unpack(plans)
    p, h = obs.shape[0], obs.shape[1]
    s, a, target = obs[:, :-1].numpy(), act[:, :-1].numpy(), obs[:, 1:].numpy()
    reached = np.empty_like(target)
    for i in range(p):
        for t in range(h - 1):
            reached[i, t] = simulator.step(s[i, t], a[i, t])
    reached_t, target_t = torch.from_numpy(reached), torch.from_numpy(target)
    err_raw = (reached_t - target_t).pow(2).sum(-1)
    normalization = as_normalization(normalization)
    if "observation" in normalization:
        norm = normalization["observation"].normalize
        err_n = (norm(reached_t.float()) - norm(target_t.float())).double().pow(2).sum(-1)
    else:
        err_n = err_raw
    out: dict[str, float] = {
        "plans": p,
        "non_finite_plans": non_finite,
        "transitions": p * (h - 1),
        "sim_mse_raw": float(err_raw.mean()),
        "sim_mse_normalized": float(err_n.mean()),
        "sim_e_raw": float(err_raw.sum(-1).mean()),
        "sim_e_normalized": float(err_n.sum(-1).mean()),
        "sim_e_first_normalized": float(err_n[:, 0].mean()),
        "sim_e_last_normalized": float(err_n[:, -1].mean()),
    }
    if energies:
        if not ("observation" in normalization and "action" in normalization):
            raise ValueError(
                "check_plans: energies need the normalization of the observation and the action "
                f"(normalization= holds {list(normalization.fields)})"
            )
        normalized = normalization.normalize_plans(plans.float(), layout)
        with torch.no_grad():
            for kind, energy in energies.items():
                device = next(energy.parameters()).device
                out[f"vae_e_{kind}"] = float(energy(normalized.to(device)).mean())
    spec = getattr(simulator, "spec", None)
    if spec is not None:
        pos = obs[..., :2].numpy()
        out["wall_state_share"] = float(spec.in_wall(pos).mean())
        crossing = _segment_crosses_wall(
            spec, pos[:, :-1].reshape(-1, 2), pos[:, 1:].reshape(-1, 2), segment_points
        )
        out["wall_crossing_share"] = float(crossing.mean())
    if episodes and all(e["success"] is not None for e in episodes):
        times = [e["time_to_goal"] for e in episodes if e["success"]]
        out["episodes"] = len(episodes)
        out["success_rate"] = len(times) / len(episodes)
        out["mean_time_to_goal"] = float(np.mean(times)) if times else math.nan
    return out
