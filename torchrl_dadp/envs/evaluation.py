"""Evaluation: normalized scores through TorchRL's ``Evaluator``, plan inconsistency E_eval (Eq. 9), plots."""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import interaction_type, set_interaction_type

from torchrl_dadp._checks import is_count
from torchrl_dadp.scores import normalized_score

__all__ = [
    "evaluate_policy",
    "with_policy_state",
    "evaluate_batched",
    "evaluate_policy_sharded",
    "pool_moments",
    "score_summary",
    "paired_difference",
    "bootstrap_interval",
    "plan_inconsistency",
    "plot_maze_plans",
    "plot_inconsistency",
]


def bootstrap_interval(
    values, *, confidence: float = 0.95, samples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(samples, len(values)), replace=True).mean(1)
    lo, hi = np.quantile(means, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


def score_summary(returns, name: str) -> dict[str, float]:
    """Mean ± standard error of normalized scores (Diffuser's ``read_results``), with a bootstrap interval.

    Examples:
        >>> s = score_summary([161.86, 23.85], "maze2d-umaze-v1")
        >>> round(s["score_mean"], 3), round(s["score_se"], 3)
        (50.0, 50.0)
    """
    returns = np.asarray(returns, dtype=np.float64)
    scores = np.asarray(normalized_score(name, returns), dtype=np.float64)
    n = len(scores)
    mean, se = mean_se(scores)
    lo, hi = bootstrap_interval(scores) if n > 1 else (float("nan"), float("nan"))
    return {
        "episodes": n,
        "return_mean": float(returns.mean()),
        "score_mean": mean,
        "score_se": se,
        "score_ci_low": lo,
        "score_ci_high": hi,
        "scores": [float(x) for x in np.atleast_1d(scores)],
    }


def mean_se(values) -> tuple[float, float]:
    """Mean and standard error (``std(ddof=1) / √n``; NaN for fewer than 2 values).

    Examples:
        >>> mean_se([1.0, 2.0, 3.0])
        (2.0, 0.5773502691896258)
        >>> mean_se([4.0])
        (4.0, nan)
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(v) == 0:
        raise ValueError("mean_se needs at least one value")
    se = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")
    return float(v.mean()), se


def claim_verdict(seed_differences, episode_differences) -> str:
    """The project's claim rule for a paired comparison over training seeds (docs/protocol.md):
    ``"better"`` / ``"worse"`` only when the mean paired difference is beyond 2 s.e. both over the
    seeds' mean differences and over all paired episodes; ``"no difference"`` otherwise; ``"–"``
    with fewer than 2 of either.

    Examples:
        >>> claim_verdict([2.0, 2.5, 1.5], [2.0, 3.0, 1.0, 2.0, 2.5, 1.5])
        'better'
        >>> claim_verdict([2.0, -1.0, 1.0], [2.0, -1.0, 1.0])
        'no difference'
    """
    if len(seed_differences) < 2 or len(episode_differences) < 2:
        return "–"
    (m, se), (me, see) = mean_se(seed_differences), mean_se(episode_differences)
    if m > 2 * se and me > 2 * see:
        return "better"
    if m < -2 * se and me < -2 * see:
        return "worse"
    return "no difference"


def paired_difference(scores, baseline) -> tuple[float, float]:
    """Mean and standard error of the per-episode differences ``scores − baseline``.

    For two policies evaluated on the same episodes (same starts, same sampling noise),
    the paired difference removes the episodes' shared difficulty from the comparison.

    Examples:
        >>> m, se = paired_difference([3.0, 5.0, 7.0], [1.0, 4.0, 5.0])
        >>> round(m, 4), round(se, 4)
        (1.6667, 0.3333)
    """
    a, b = np.asarray(scores, dtype=np.float64), np.asarray(baseline, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or len(a) < 2:
        raise ValueError(
            f"paired_difference needs two equal-length lists of >= 2 episodes, got {a.shape} and {b.shape}"
        )
    return mean_se(a - b)


def with_policy_state(env, policy):
    """``env`` with the state entries ``policy`` carries between steps (its TensorDict primer).

    For a policy with ``make_tensordict_primer()`` (a :class:`~torchrl_dadp.modules.DADPPlanner`,
    TorchRL's ``TdMpc2Planner``, an LSTM policy) whose entries ``env`` does not yet produce,
    a ``TransformedEnv(env, primer)`` (``env`` itself is left as it is); otherwise ``env``.
    """
    make = getattr(policy, "make_tensordict_primer", None)
    if make is None:
        return env
    from torchrl.envs import TransformedEnv

    primer = make()
    have = set(env.observation_spec.keys(True, True))
    if all(key in have for key in primer.primers.keys(True, True)):
        return env
    return TransformedEnv(env, primer, auto_unwrap=False)


@contextlib.contextmanager
def _caller_interaction_type():
    """Give the caller back its interaction type: TorchRL's ``Evaluator`` evaluates under
    ``ExplorationType.DETERMINISTIC`` and, with ``backend="process"``, its persistent collector
    iterator keeps that setting for the whole process after ``shutdown()`` (a planner run after it
    would then plan with seeded noise)."""
    with set_interaction_type(interaction_type()):
        yield


def evaluate_policy(
    env,
    policy,
    *,
    num_episodes: int,
    max_steps: int,
    score_name: str,
    seed: int | None = 0,
    backend: str = "thread",
    num_workers: int = 1,
) -> tuple[dict[str, float], TensorDictBase]:
    """Run ``num_episodes`` episodes through :class:`torchrl.collectors.Evaluator` and summarize the scores.

    Returns ``(summary, episodes)``: :func:`score_summary` of the episode
    returns and the Evaluator's per-episode TensorDict. With a ``seed``, two
    policies evaluated alike start each episode from the same state.

    ``num_workers > 1`` shards the episodes over processes with TorchRL's own
    machinery: ``env`` must then be a callable building one env, the Evaluator
    steps a ``ParallelEnv(num_workers, env)`` and the policy acts on the batch
    of workers (a :class:`~torchrl_dadp.modules.DADPPlanner` plans for all of
    them in one batched diffusion call, replanning per worker at its own episode
    starts). Episodes then start from the workers' seeds (``seed + k``), not
    from the single-process sequence.
    """
    if not is_count(num_episodes):
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes!r}")
    from torchrl.collectors import Evaluator

    if num_workers < 1:
        raise ValueError(f"num_workers must be >= 1, got {num_workers}")
    close = False
    if num_workers > 1:
        from torchrl.envs import ParallelEnv

        if not callable(env) or hasattr(env, "rollout"):
            raise ValueError("num_workers > 1 needs env to be a callable that builds one env")
        env = ParallelEnv(num_workers, env)
        close = True
    env = with_policy_state(env, policy)
    evaluator = Evaluator(
        env,
        policy,
        num_trajectories=num_episodes,
        max_steps=max_steps,
        backend=backend,
        dump_video=False,
    )
    with _caller_interaction_type():
        try:
            episodes = evaluator.evaluate_episodes(seed=seed)
        finally:
            evaluator.shutdown()
            if close and not env.is_closed:
                env.close()
    return score_summary(episodes["episode_reward"].reshape(-1).tolist(), score_name), episodes


def evaluate_batched(
    make_env,
    policy,
    *,
    num_episodes: int,
    max_steps: int,
    score_name: str,
    seed: int | None = 0,
) -> tuple[dict[str, float], TensorDictBase]:
    """All ``num_episodes`` episodes at once, in one process: a TorchRL ``SerialEnv`` of that many envs.

    The policy acts on the whole batch at every step, so a
    :class:`~torchrl_dadp.modules.DADPPlanner` denoises the plans of every episode that
    replans in one batch (×3.08 the episodes per second of :func:`evaluate_policy` on
    U-Maze, docs/alignment.md). Episodes are seeded by ``SerialEnv.set_seed(seed)`` (env k
    gets TorchRL's k-th derived seed), so two policies evaluated alike start from the
    same states. Each env contributes its first episode: steps after its first ``done``
    (an env reset by the rollout) are masked out. The rollout stops once every env has ended
    its first episode (TorchRL's partial steps: an env that is done is no longer stepped and
    its entries repeat), so ``max_steps`` bounds it instead of fixing its length; the episodes
    are the ones a full-length rollout gives.

    Returns:
        ``(summary, rollout)``: :func:`score_summary` of the first-episode returns (plus
        ``episode_length`` statistics) and the ``[num_episodes, T]`` rollout (``T <= max_steps``) with
        ``("collector", "mask")`` marking each env's first episode.
    """
    from torchrl.envs import SerialEnv

    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    threads = torch.get_num_threads()  # SerialEnv.close() may raise it: kept as it was
    env = with_policy_state(SerialEnv(num_episodes, make_env), policy)
    try:
        if seed is not None:
            env.set_seed(seed)
        rollout = env.rollout(
            max_steps,
            policy=policy,
            break_when_any_done=False,
            break_when_all_done=True,
            auto_cast_to_device=True,
        )
    finally:
        if not env.is_closed:
            env.close()
        torch.set_num_threads(threads)
    done = rollout.get(("next", "done")).reshape(num_episodes, -1).to(torch.int64)
    first = (done.cumsum(-1) - done) == 0  # up to and including the first done
    rewards = rollout.get(("next", "reward")).reshape(num_episodes, -1)
    returns = (rewards * first).sum(-1)
    rollout.set(("collector", "mask"), first.reshape(rollout.shape))
    summary = score_summary(returns.tolist(), score_name)
    summary["episode_length_mean"] = float(first.sum(-1).double().mean())
    return summary, rollout


def pool_moments(means, stds, counts) -> tuple[float, float]:
    """Mean and standard error of the union of groups given their means, sample stds (ddof 1), sizes.

    Examples:
        >>> m, se = pool_moments([1.0, 3.0], [0.0, 0.0], [2, 2])  # samples 1, 1, 3, 3
        >>> m, round(se, 6)
        (2.0, 0.57735)
    """
    n = sum(counts)
    mean = sum(c * m for c, m in zip(counts, means)) / n
    ss = sum((c - 1) * s**2 + c * (m - mean) ** 2 for c, m, s in zip(counts, means, stds) if c)
    return mean, (math.sqrt(ss / (n - 1) / n) if n > 1 else float("nan"))


def _seeded_env(make_env, seed: int, primer=None):
    env = make_env()
    env.set_seed(seed)
    if primer is not None:
        from torchrl.envs import TransformedEnv

        env = TransformedEnv(env, primer.clone(), auto_unwrap=False)
    return env


def evaluate_policy_sharded(
    make_env,
    make_policy,
    *,
    num_workers: int,
    num_episodes: int,
    score_name: str,
    seed: int = 0,
) -> dict[str, float]:
    """Shard ``num_episodes`` over ``num_workers`` processes, each a TorchRL ``Evaluator(backend="process")``.

    Every worker builds its own env (``make_env()``, seeded ``seed + 1000 k``) and
    policy (``make_policy()``; TorchRL may pass the env) in a spawned child process, so planners run in
    parallel, not batched in one process. ``make_env`` and ``make_policy`` must be
    picklable (module-level functions or ``functools.partial`` of them). The
    workers' means and standard deviations are pooled into mean ± s.e. of the
    normalized score (``score_ci_*`` are not available from pooled moments).
    Episodes end at the env's own time limit (the env factories set D4RL's).
    """
    import functools

    from torchrl.collectors import Evaluator

    if num_workers < 1 or num_episodes < num_workers:
        raise ValueError(
            f"need 1 <= num_workers <= num_episodes, got {num_workers} workers for {num_episodes} episodes"
        )
    # the policy's state entries (a planner's plan), built once here for every worker's env
    probe = make_policy()
    primer = probe.make_tensordict_primer() if hasattr(probe, "make_tensordict_primer") else None
    del probe
    shares = [
        num_episodes // num_workers + (k < num_episodes % num_workers) for k in range(num_workers)
    ]
    evaluators = [
        Evaluator(
            functools.partial(_seeded_env, make_env, seed + 1000 * k, primer),
            policy_factory=make_policy,
            num_trajectories=n,
            max_steps=None,  # the env's own time limit ends episodes (a StepCounter is present)
            backend="process",
            dump_video=False,
        )
        for k, n in enumerate(shares)
    ]
    with _caller_interaction_type():
        try:
            for evaluator in evaluators:
                evaluator.trigger_eval()
            results = [evaluator.wait() for evaluator in evaluators]
        finally:
            for evaluator in evaluators:
                evaluator.shutdown()
    means, stds, counts = [], [], []
    for r in results:
        key = next(k for k in r if k.endswith("reward") and not k.endswith("std"))
        means.append(float(r[key]))
        stds.append(float(r[key + "_std"]))
        counts.append(int(r[key.replace("reward", "num_episodes")]))
    n = sum(counts)
    mean, se = pool_moments(means, stds, counts)
    score = float(normalized_score(score_name, mean))
    return {
        "episodes": n,
        "return_mean": mean,
        "score_mean": score,
        "score_se": float(normalized_score(score_name, mean + se)) - score,
        "workers": num_workers,
    }


def plan_inconsistency(
    rollout: TensorDictBase,
    layout,
    *,
    plan_key=("planner", "trajectory"),
    step_key=("planner", "step"),
) -> torch.Tensor:
    """E_eval per executed step (Eq. 9): ``‖s_{t+1, plan} − s_{t+1, sim}‖₂``.

    For each step of a planner rollout, the planned next state (the plan
    made at the last replanning step, advanced by the steps executed since)
    against the state the simulator reached. With ``action_mode="plan"`` the
    executed actions are the planned ones, so this is Eq. 9's simulator
    roll-out of the plan. The sum over steps is E_eval; the series is Fig. 3b.

    Returns:
        ``[*batch, T]`` errors; also written to the rollout at ``("planner", "inconsistency")``.
    """
    plans = rollout.get(plan_key)
    steps = rollout.get(step_key).squeeze(-1)
    horizon = plans.shape[-2]
    plan_obs, _ = layout.unpack(plans)
    nxt = (steps + 1).clamp_max(horizon - 1)
    planned = plan_obs.gather(
        -2, nxt[..., None, None].expand(*nxt.shape, 1, plan_obs.shape[-1])
    ).squeeze(-2)
    err = (planned - rollout.get(("next", "observation"))).norm(dim=-1)
    rollout.set(("planner", "inconsistency"), err.unsqueeze(-1))
    return err


def _save(fig, path: str | os.PathLike) -> Path:
    from torchrl_dadp.files import atomic_path

    path = Path(path)
    with atomic_path(path, overwrite=True) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    return path


def plot_maze_plans(
    rollout: TensorDictBase, spec, layout, path, *, title: str = "", max_plans: int = 8
) -> Path:
    """Planned vs executed paths on the maze map (Fig. 3a), saved as an image.

    At most ``max_plans`` plans are drawn, evenly spaced over the episode and coloured from
    early (light) to late (dark), so the figure stays readable when the planner replans often;
    the legend says how many of the episode's plans are shown.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 5))
    rows, cols = spec.shape
    for r, c in np.argwhere(spec.walls):
        x, y = spec.cell_centre((r, c))
        ax.add_patch(plt.Rectangle((x - 0.5, y - 0.5), 1, 1, color="0.3"))
    executed = rollout["observation"][..., :2].reshape(-1, 2).numpy()
    ax.plot(executed[:, 0], executed[:, 1], "-", color="tab:blue", lw=2, label="executed", zorder=3)
    steps = rollout["planner", "step"].reshape(-1)
    plans = rollout["planner", "trajectory"].reshape(
        -1, *rollout["planner", "trajectory"].shape[-2:]
    )
    starts = torch.nonzero(steps == 0).reshape(-1).tolist()
    if len(starts) > max_plans:
        chosen = np.unique(np.linspace(0, len(starts) - 1, max_plans).round().astype(int))
        starts = [starts[k] for k in chosen]
        shown = f"planned ({len(starts)} of {int((steps == 0).sum())})"
    else:
        shown = "planned"
    colours = plt.cm.Oranges(np.linspace(0.45, 1.0, max(len(starts), 1)))
    for k, i in enumerate(starts):
        plan_obs, _ = layout.unpack(plans[i])
        ax.plot(
            plan_obs[:, 0].numpy(),
            plan_obs[:, 1].numpy(),
            "--",
            color=colours[k],
            lw=1,
            label=shown if k == 0 else None,
        )
    goal = rollout.get("desired_goal", None)
    if goal is not None:
        g = goal.reshape(-1, 2)[0].numpy()
        ax.plot(*g, "*", color="tab:red", ms=15, label="goal")
    ax.set_xlim(-cols / 2, cols / 2)
    ax.set_ylim(-rows / 2, rows / 2)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    path = _save(fig, path)
    plt.close(fig)
    return path


def plot_inconsistency(
    series: Mapping[str, Sequence[float]], path, *, title: str = "E_eval per step"
) -> Path:
    """E_eval over time for several variants (Fig. 3b), saved as an image."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, values in series.items():
        ax.plot(np.asarray(values), label=name)
    ax.set_xlabel("environment step")
    ax.set_ylabel("‖s_plan − s_sim‖")
    ax.set_title(title)
    ax.legend()
    path = _save(fig, path)
    plt.close(fig)
    return path
