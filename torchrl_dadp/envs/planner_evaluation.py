"""One planner's evaluation: seeded episodes, the plans it made, their simulator check.

The DADP app, ``python -m torchrl_dadp.pretrained evaluate`` and the alignment benchmark all
evaluate planners this way, so their numbers are comparable: the global RNG seeded with the episode
seed before the episodes (common random numbers: two planners evaluated with one seed draw the same
sampling noise), the episodes batched in one env (:func:`evaluate_batched`) or run one by one in
``env`` (:func:`evaluate_policy`), and the first ``check_plans`` plans replayed in the simulator
(:func:`check_plans`).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping

import torch

from torchrl_dadp._checks import is_count
from torchrl_dadp.envs.evaluation import evaluate_batched, evaluate_policy
from torchrl_dadp.envs.plan_check import PlanRecorder, check_plans

__all__ = ["evaluate_planner"]


def evaluate_planner(
    planner,
    task,
    *,
    episodes: int,
    seed: int,
    env=None,
    check: int | None = 0,
    simulator=None,
    energies: Mapping[str, torch.nn.Module] | None = None,
    progress: bool = False,
):
    """Evaluate ``planner`` on ``episodes`` episodes of an :class:`~torchrl_dadp.envs.EvalTask`.

    Args:
        planner: a :class:`~torchrl_dadp.modules.DADPPlanner`.
        task: the :class:`~torchrl_dadp.envs.EvalTask` (envs, episode length, score name).

    Keyword Args:
        episodes (int): how many episodes.
        seed (int): their seed (TorchRL's seeds from it, env by env; and the global RNG's, set
            first).
        env: an env to run the episodes in one by one; ``None`` (default): all of them batched.
        check (int or None): how many of the plans made to replay in ``simulator`` (0: none,
            ``None``: all).
        simulator, energies: :func:`check_plans`' (the VAE energies of the same plans).
        progress (bool): a tqdm bar of the episodes ended, on stderr (batched evaluation).

    Returns:
        ``(summary, first, record)``: the score summary (``score_mean``, ``score_se``, ``scores``,
        ... with ``seconds_per_step`` and, when ``check``, ``plan_check``), the
        first env's episode of a batched evaluation (``None`` otherwise) and the
        :class:`PlanRecorder` of every plan made.
    """
    if not is_count(episodes):
        raise ValueError(f"episodes={episodes!r}: expected an integer >= 1")
    settings = dict(
        num_episodes=episodes, max_steps=task.max_steps, score_name=task.score_name, seed=seed
    )
    torch.manual_seed(seed)  # common random numbers
    start = time.perf_counter()
    with PlanRecorder(planner) as record:
        if env is None:  # every episode's plans in one denoiser batch
            make_env = functools.partial(task.make_env, None)
            summary, rollout = evaluate_batched(make_env, planner, progress=progress, **settings)
            steps = rollout.numel()
            first = rollout[0][rollout[0].get(("collector", "mask"))]  # env 0's episode
        else:
            summary, episodes_td = evaluate_policy(env, planner, **settings)
            steps = int(episodes_td["episode_length"].sum())
            first = None
    summary["seconds_per_step"] = (time.perf_counter() - start) / max(steps, 1)
    if check is None or check > 0:
        summary["plan_check"] = check_plans(
            record.plans[:check],
            simulator,
            planner.layout,
            normalization=planner.normalization,
            energies=energies,
            episodes=record.episodes,
        )
    return summary, first, record
