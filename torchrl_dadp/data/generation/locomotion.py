"""Locomotion datasets with the D4RL protocol (Fu et al. 2020; ``scripts/generation/mujoco``).

Behaviour policies are SAC actors trained with TorchRL's own pieces
(``examples/sac/sac.py``): tanh-Gaussian MLPs, two ReLU hidden layers of
256, as rlkit's. Levels, as D4RL builds them:

* ``random``: uniform actions.
* ``medium``: stochastic rollouts of the checkpoint whose evaluation return is
  nearest one third of the D4RL expert reference (Hopper: 3234.3 / 3).
* ``medium-replay``: the SAC run's replay buffer up to that checkpoint.
* ``medium-expert``: ``medium`` followed by rollouts of the best checkpoint.

Episodes end at termination or after 1000 steps (``timeouts``). Only complete
episodes are kept, and the concatenation is then cut to exactly ``steps``
transitions (D4RL's ``collect_data.py``), so the last episode may be cut short
(it ends with a timeout flag).

Deviations from D4RL: Gymnasium ``*-v5`` envs (mujoco 3+/4) instead of
mujoco-py ``*-v2``-era envs; TorchRL SAC instead of rlkit SAC; "expert" is the
best checkpoint of one short run, not a fully trained policy.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

from torchrl_dadp.data.scores import reference_score

__all__ = [
    "LEVELS",
    "make_sac_actor",
    "save_actor_checkpoint",
    "load_actor_checkpoint",
    "select_checkpoints",
    "rollout_episodes",
    "export_actors",
]

LEVELS = ("random", "medium", "medium-replay", "medium-expert")
MAX_EPISODE_STEPS = 1000


def make_sac_actor(
    observation_dim: int,
    action_dim: int,
    *,
    hidden_sizes: Sequence[int] = (256, 256),
    low: float | torch.Tensor = -1.0,
    high: float | torch.Tensor = 1.0,
) -> ProbabilisticActor:
    """A tanh-Gaussian SAC actor reading ``observation`` and writing ``action``.

    Examples:
        >>> actor = make_sac_actor(11, 3)
        >>> from tensordict import TensorDict
        >>> actor(TensorDict({"observation": torch.zeros(4, 11)}, [4]))["action"].shape
        torch.Size([4, 3])
    """
    net = nn.Sequential(
        MLP(
            in_features=observation_dim,
            out_features=2 * action_dim,
            num_cells=list(hidden_sizes),
            activation_class=nn.ReLU,
        ),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=False,
    )


def save_actor_checkpoint(path: str | os.PathLike, actor: nn.Module, **meta) -> Path:
    """Save ``actor``'s weights with metadata (env, frames, returns, sizes), atomically."""
    from torchrl_dadp.data.formats import atomic_path

    path = Path(path)
    with atomic_path(path, overwrite=True) as tmp:
        torch.save({"state_dict": actor.state_dict(), "meta": meta}, tmp)
    return path


def load_actor_checkpoint(path: str | os.PathLike) -> tuple[ProbabilisticActor, dict]:
    """Rebuild the actor saved by :func:`save_actor_checkpoint`; returns ``(actor, meta)``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"actor checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        meta = payload["meta"]
        actor = make_sac_actor(
            meta["observation_dim"], meta["action_dim"], hidden_sizes=meta["hidden_sizes"]
        )
        actor.load_state_dict(payload["state_dict"])
    except (KeyError, RuntimeError, EOFError, TypeError) as err:
        raise ValueError(f"{path}: not a torchrl_dadp SAC actor checkpoint ({err})") from err
    return actor, meta


def select_checkpoints(index: Sequence[dict], env_name: str) -> dict:
    """Pick D4RL's medium (return nearest 1/3 of the expert reference) and best checkpoints.

    Args:
        index: entries with ``frames`` and ``eval_return`` (the run's ``index.json``).
        env_name: e.g. ``"Hopper-v5"``; its D4RL reference gives the target.
    """
    if not index:
        raise ValueError("no checkpoints to choose from")
    target = reference_score(env_name).max / 3
    medium = min(index, key=lambda e: (abs(e["eval_return"] - target), e["frames"]))
    expert = max(index, key=lambda e: e["eval_return"])
    return {"medium": medium, "expert": expert, "target_return": target}


@torch.no_grad()
def rollout_episodes(
    env_name: str,
    actor: nn.Module | None,
    *,
    steps: int,
    seed: int,
    num_envs: int = 16,
    max_episode_steps: int = MAX_EPISODE_STEPS,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """Collect complete episodes until ``steps`` transitions, in D4RL format.

    ``num_envs`` Gymnasium envs step side by side with one batched policy
    forward (``actor`` samples stochastic actions; ``None`` is uniform random).
    Completed episodes are appended in completion order; the result is cut to
    exactly ``steps`` rows. Deterministic for a given seed.

    Returns:
        dict with ``observations``, ``next_observations``, ``actions``,
        ``rewards``, ``terminals``, ``timeouts``, ``infos/qpos``, ``infos/qvel``.
    """
    from tqdm.auto import tqdm

    envs = [gym.make(env_name, max_episode_steps=max_episode_steps) for _ in range(num_envs)]
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    obs = np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(envs)])
    for i, env in enumerate(envs):
        env.action_space.seed(seed + 1000 + i)
    low, high = envs[0].action_space.low, envs[0].action_space.high
    if actor is not None and not (np.all(low == -1.0) and np.all(high == 1.0)):
        raise ValueError(
            f"{env_name}: SAC actors here emit actions in [-1, 1], the env wants [{low}, {high}]"
        )
    net = None if actor is None else actor[0].module  # MLP + NormalParamExtractor, no TensorDict
    current = [_empty_episode() for _ in envs]
    done_eps: list[dict] = []
    collected = 0
    bar = tqdm(total=steps, desc=f"{env_name} rollouts", unit="step", disable=not progress)
    episode_seed = seed + num_envs
    while collected < steps:
        if actor is None:
            actions = rng.uniform(low, high, size=(num_envs, len(low))).astype(np.float32)
        else:
            actions = _sample_actions(net, obs, generator)
        for i, env in enumerate(envs):
            ep = current[i]
            ep["qpos"].append(env.unwrapped.data.qpos.copy())
            ep["qvel"].append(env.unwrapped.data.qvel.copy())
            next_obs, reward, terminated, truncated, _ = env.step(actions[i])
            ep["obs"].append(obs[i])
            ep["next_obs"].append(next_obs)
            ep["act"].append(actions[i])
            ep["rew"].append(reward)
            ep["term"].append(terminated)
            ep["trunc"].append(truncated and not terminated)
            if terminated or truncated:
                done_eps.append(ep)
                collected += len(ep["act"])
                bar.update(len(ep["act"]))
                current[i] = _empty_episode()
                next_obs, _ = env.reset(seed=episode_seed)
                episode_seed += 1
            obs[i] = next_obs
    bar.close()
    for env in envs:
        env.close()
    arrays = {
        "observations": np.concatenate([e["obs"] for e in done_eps]).astype(np.float32),
        "next_observations": np.concatenate([e["next_obs"] for e in done_eps]).astype(np.float32),
        "actions": np.concatenate([e["act"] for e in done_eps]).astype(np.float32),
        "rewards": np.concatenate([e["rew"] for e in done_eps]).astype(np.float32),
        "terminals": np.concatenate([e["term"] for e in done_eps]).astype(bool),
        "timeouts": np.concatenate([e["trunc"] for e in done_eps]).astype(bool),
        "infos/qpos": np.concatenate([e["qpos"] for e in done_eps]).astype(np.float32),
        "infos/qvel": np.concatenate([e["qvel"] for e in done_eps]).astype(np.float32),
    }
    arrays = {k: v[:steps] for k, v in arrays.items()}
    if not (arrays["terminals"][-1] or arrays["timeouts"][-1]):
        arrays["timeouts"][-1] = True  # the cut closes the last episode
    return arrays


def _empty_episode() -> dict[str, list]:
    return {k: [] for k in ("obs", "next_obs", "act", "rew", "term", "trunc", "qpos", "qvel")}


def _sample_actions(net: nn.Module, obs: np.ndarray, generator: torch.Generator) -> np.ndarray:
    """tanh(loc + scale·ε): a TanhNormal sample on [-1, 1], from the actor's raw network."""
    loc, scale = net(torch.from_numpy(obs.astype(np.float32)))
    noise = torch.randn(loc.shape, generator=generator)
    return torch.tanh(loc + scale * noise).numpy().astype(np.float32)


def export_actors(run: str | os.PathLike, env_name: str, out_dir: str | os.PathLike) -> dict:
    """Copy a SAC run's medium and expert actors to ``out_dir`` with ``selection.json``.

    ``selection.json`` records both chosen checkpoints (file, frames, evaluation
    returns), the target return and the run's whole evaluation history, so the
    shipped actors regenerate the datasets without the run folder.
    """
    import shutil

    from torchrl_dadp.data.formats import atomic_path

    run, out_dir = Path(run), Path(out_dir)
    index = json.loads((run / "index.json").read_text())
    selection = select_checkpoints(index, env_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    for key in ("medium", "expert"):
        shutil.copy2(run / selection[key]["path"], out_dir / f"{key}.pt")
        selection[key] = {**selection[key], "file": f"{key}.pt"}
    selection["env_name"] = env_name
    selection["history"] = [
        {"frames": e["frames"], "eval_return": e["eval_return"], "wall_s": e.get("wall_s")}
        for e in index
    ]
    with atomic_path(out_dir / "selection.json", overwrite=True) as tmp:
        tmp.write_text(json.dumps(selection, indent=1) + "\n")
    return selection


def write_index(path: str | os.PathLike, entries: Sequence[dict]) -> None:
    """Write a run's checkpoint index (``index.json``) atomically."""
    from torchrl_dadp.data.formats import atomic_path

    with atomic_path(path, overwrite=True) as tmp:
        tmp.write_text(json.dumps(list(entries), indent=1))
