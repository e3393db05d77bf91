"""Minari datasets, read with :class:`minari.MinariDataset` (not
:class:`~torchrl.data.datasets.MinariExperienceReplay`, whose local conversion writes all-zero
tensors); dict observations (PointMaze) flattened as TorchRL's ``GymEnv`` lays them out. The
writer is :mod:`torchrl_dadp.data.formats`."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from torchrl_dadp.data.errors import DatasetError
from torchrl_dadp.data.readers.d4rl import GOAL_KEYS


def resolve_minari_path(dataset_id: str, root: str | os.PathLike | None = None) -> Path:
    """The ``data`` folder of Minari dataset ``dataset_id``.

    Looks under ``root``, else ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``.
    """
    base = Path(
        root or os.environ.get("MINARI_DATASETS_PATH") or Path.home() / ".minari" / "datasets"
    )
    path = base / dataset_id / "data"
    if not (path / "metadata.json").is_file():
        raise FileNotFoundError(
            f"Minari dataset {dataset_id!r} not found: no {path / 'metadata.json'} "
            "(set MINARI_DATASETS_PATH or pass root=)"
        )
    return path


def _flatten_obs(obs, origin: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Flatten a Minari observation (array or dict) into (observation, goal entries)."""
    if isinstance(obs, Mapping):
        goals = {k: np.asarray(obs[k]) for k in GOAL_KEYS if k in obs}
        rest = [k for k in sorted(obs) if k not in GOAL_KEYS]
        if not rest:
            raise DatasetError(f"{origin}: dict observation has no non-goal entry ({sorted(obs)})")
        parts = []
        for k in rest:
            v = obs[k]
            if isinstance(v, Mapping):
                raise DatasetError(f"{origin}: nested dict observation {k!r} is not supported")
            v = np.asarray(v)
            parts.append(v.reshape(v.shape[0], -1))
        return np.concatenate(parts, axis=-1), goals
    obs = np.asarray(obs)
    return obs.reshape(obs.shape[0], -1), {}


def _flatten_infos(infos, prefix="infos") -> dict[str, np.ndarray]:
    out = {}
    for k, v in (infos or {}).items():
        if isinstance(v, Mapping):
            out.update(_flatten_infos(v, f"{prefix}/{k}"))
        else:
            v = np.asarray(v)
            if v.dtype.kind in "biuf":
                out[f"{prefix}/{k}"] = v
    return out


def read_minari(path_or_id: str | os.PathLike, root: str | os.PathLike | None = None):
    """Read a Minari dataset into D4RL-named arrays with ``next_observations``.

    Episodes are concatenated in order; the last step of each is marked in
    ``"episode_ends"``. Values equal what ``minari.load_dataset`` reads.
    """
    import minari

    path = Path(path_or_id)
    if not (path / "metadata.json").is_file():
        path = resolve_minari_path(str(path_or_id), root)
    try:
        dataset = minari.MinariDataset(path)
    except Exception as err:  # minari raises several types for broken metadata
        raise DatasetError(f"{path}: not a readable Minari dataset ({err})") from err
    columns: dict[str, list] = {}

    def add(key, value):
        columns.setdefault(key, []).append(value)

    origin = str(path)
    for episode in dataset.iterate_episodes():
        steps = len(episode.actions)
        if steps == 0:
            continue
        obs, goals = _flatten_obs(episode.observations, origin)
        if obs.shape[0] != steps + 1:
            raise DatasetError(
                f"{origin}: episode {episode.id} has {obs.shape[0]} observations for "
                f"{steps} actions; expected {steps + 1}"
            )
        add("observations", obs[:-1])
        add("next_observations", obs[1:])
        for k, v in goals.items():
            add(k, v[:-1])
            add(f"next_{k}", v[1:])
        add("actions", np.asarray(episode.actions).reshape(steps, -1))
        add("rewards", np.asarray(episode.rewards).reshape(steps))
        add("terminals", np.asarray(episode.terminations).reshape(steps))
        add("timeouts", np.asarray(episode.truncations).reshape(steps))
        ends = np.zeros(steps, dtype=bool)
        ends[-1] = True
        add("episode_ends", ends)
        for k, v in _flatten_infos(episode.infos).items():
            if v.shape[0] == steps + 1:
                add(k, v[:-1])
    if not columns:
        raise DatasetError(f"{origin}: the dataset holds no transitions")
    lengths = {k: len(v) for k, v in columns.items()}
    n_episodes = lengths["actions"]
    arrays = {k: np.concatenate(v) for k, v in columns.items() if len(v) == n_episodes}
    arrays["_origin"] = origin
    return arrays
