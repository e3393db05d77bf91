"""Evaluation: normalized scores through TorchRL's ``Evaluator`` (one episode after the other,
all at once, or sharded over processes) and the plan inconsistency E_eval (Eq. 9).
Statistics: :mod:`torchrl_dadp.envs.statistics`; figures: :mod:`torchrl_dadp.envs.plots`."""

from __future__ import annotations

import contextlib

import torch
from tensordict import TensorDictBase
from tensordict.nn import interaction_type, set_interaction_type

from torchrl_dadp._checks import is_count
from torchrl_dadp.envs.statistics import pool_moments, score_summary
from torchrl_dadp.scores import normalized_score

__all__ = [
    "evaluate_policy",
    "with_policy_state",
    "evaluate_batched",
    "evaluate_policy_sharded",
    "plan_inconsistency",
]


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
    progress: bool = False,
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

    With ``progress``, a tqdm bar on stderr counts the episodes that have ended (the env steps
    so far beside it).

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
    bar = _EpisodeBar(num_episodes, max_steps) if progress else None
    try:
        if seed is not None:
            env.set_seed(seed)
        rollout = env.rollout(
            max_steps,
            policy=policy,
            break_when_any_done=False,
            break_when_all_done=True,
            auto_cast_to_device=True,
            callback=bar,
        )
    finally:
        if bar is not None:
            bar.close()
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


class _EpisodeBar:
    """``EnvBase.rollout``'s ``callback``: a tqdm bar (stderr) of the batch's first episodes ended."""

    def __init__(self, num_episodes: int, max_steps: int):
        from tqdm.auto import tqdm

        self.bar = tqdm(total=num_episodes, desc="episodes", unit="episode", leave=False)
        self.ended = torch.zeros(num_episodes, dtype=torch.bool)
        self.max_steps = max_steps
        self.steps = 0

    def __call__(self, env, tensordict) -> None:
        self.steps += 1
        # the step's output, or (a rollout that stops when all are done) the next step's input
        done = tensordict.get(("next", "done"), None)
        done = tensordict.get("done") if done is None else done
        done = done.reshape(-1).cpu()
        new = int((done & ~self.ended).sum())
        self.ended |= done
        self.bar.set_postfix_str(f"step {self.steps}/{self.max_steps}", refresh=False)
        self.bar.update(new)  # at most every tqdm's mininterval on screen

    def close(self) -> None:
        self.bar.update(int((~self.ended).sum()))  # the last step ends the rest (a time limit)
        self.bar.close()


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
