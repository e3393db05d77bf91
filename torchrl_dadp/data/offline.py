"""Offline datasets as TorchRL replay buffers of transitions in TED layout.

:func:`load_offline_dataset` reads D4RL HDF5 files, Minari datasets, TorchRL
replay buffers and TensorDicts of transitions (e.g. a collector's output) into
one layout, in the original order:

=============================  ====================  ==========================
key                            shape                 meaning
=============================  ====================  ==========================
``observation``                ``[N, obs_dim]``      float32
``action``                     ``[N, act_dim]``      float32
``("next", "observation")``    ``[N, obs_dim]``      float32
``("next", "reward")``         ``[N, 1]``            float32
``("next", "terminated")``     ``[N, 1]``            bool: a true termination
``("next", "truncated")``      ``[N, 1]``            bool: any other episode end
``("next", "done")``           ``[N, 1]``            terminated | truncated
``episode``                    ``[N]``               int64, 0, 1, … in order
``desired_goal`` (+ ``next``)  ``[N, goal_dim]``     goal-conditioned data only
``("info", k)``                ``[N, …]``            per-step infos (``infos/k``)
=============================  ====================  ==========================

Decisions (documented where they matter):

* **D4RL files are read with h5py, not** :class:`~torchrl.data.datasets.D4RLExperienceReplay`,
  which drops the last transition, zeroes ``("next", "observation")`` at
  every done and only loads files named in its URL table. Its URL table is
  still used to resolve ``"d4rl:<name>"`` to the upstream file name.
* **Minari datasets are read with** :class:`minari.MinariDataset`, not
  :class:`~torchrl.data.datasets.MinariExperienceReplay`, whose local
  conversion writes all-zero tensors (``memmap_like`` does not copy values;
  torchrl 0.13–0.15).
* **Without ``next_observations``** (D4RL Maze2D files) the next observation
  is ``observations[t + 1]`` inside an episode, and the last step of each
  episode, which has none, is dropped (as Diffuser does); the count is in
  ``buffer.metadata["dropped_steps"]``.
* **Dict observations** (PointMaze) become one flat ``observation`` vector
  (the non-goal entries, in key order), with ``desired_goal`` and
  ``achieved_goal`` under their own keys, as TorchRL's ``GymEnv`` lays out
  the same env.
* **Maze2D re-segmentation** (``maze2d_goal=``): episode ends become
  Diffuser's goal departures (see :func:`~torchrl_dadp.data.goal_departures`)
  plus true terminations; the stored timeouts are ignored.
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler, TensorStorage

from torchrl_dadp.data.episodes import episode_ids_from_ends, episode_lengths, goal_departures
from torchrl_dadp.data.errors import DatasetError
from torchrl_dadp.data.returns import discounted_returns
from torchrl_dadp.data.windows import TrajectoryWindowSampler, window_statistics

__all__ = [
    "OfflineReplayBuffer",
    "load_offline_dataset",
    "read_d4rl_hdf5",
    "read_minari",
    "transitions_from_tensordict",
    "resolve_d4rl_path",
    "resolve_minari_path",
    "D4RL_REQUIRED_KEYS",
    "D4RL_USED_KEYS",
]

D4RL_REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals")
GOAL_KEYS = ("desired_goal", "achieved_goal")
_PREFIX = re.compile(r"^([A-Za-z][A-Za-z0-9_+.-]*):(?!//)(.*)$")


class OfflineReplayBuffer(TensorDictReplayBuffer):
    """A :class:`~torchrl.data.TensorDictReplayBuffer` over a static offline dataset.

    Built by :func:`load_offline_dataset`. ``metadata`` records the source,
    sizes, segmentation and, with a window sampler, the window statistics.
    """

    def __init__(self, transitions: TensorDictBase, *, metadata: dict[str, Any], **kwargs):
        super().__init__(storage=TensorStorage(transitions), **kwargs)
        self._transitions = transitions
        self.metadata = metadata
        self._digest = None

    @property
    def transitions(self) -> TensorDictBase:
        """The stored transitions ``[N]``, untransformed."""
        return self._transitions

    @property
    def horizon(self) -> int | None:
        """The window length of a buffer built with ``horizon=H`` (``None``: single transitions)."""
        return self.metadata.get("windows", {}).get("horizon")

    def sample(self, batch_size: int | None = None, *args, **kwargs):
        """``batch_size`` windows ``[batch_size, H]`` of a window buffer (single transitions
        ``[batch_size]`` otherwise): the count means what
        ``load_offline_dataset(..., batch_size=...)`` means. Without it, the buffer's own.

        TorchRL's samplers count transitions; this buffer converts, so ``rb.sample(8)`` on
        windows of 128 steps draws 8 windows (1024 transitions)."""
        if batch_size is None or self.horizon is None:
            return super().sample(batch_size, *args, **kwargs)
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive int (windows), got {batch_size!r}")
        with warnings.catch_warnings():  # windows, not TorchRL's transitions: no conflict
            warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")
            return super().sample(batch_size * self.horizon, *args, **kwargs)

    def digest(self) -> str:
        """SHA-256 of the stored transitions (every entry in key order: name, dtype, shape, bytes).

        Equal for two loads of the same data, whatever its file; the apps record it with a
        trainer state so that one trained on other data is not resumed. Computed once.

        Examples:
            >>> import numpy as np
            >>> from torchrl_dadp.data import load_offline_dataset
            >>> arrays = {"observations": np.zeros((4, 2), np.float32),
            ...           "actions": np.zeros((4, 1), np.float32),
            ...           "rewards": np.ones(4, np.float32), "terminals": np.eye(4, dtype=bool)[3]}
            >>> a = load_offline_dataset(arrays).digest()
            >>> a == load_offline_dataset(dict(arrays)).digest(), len(a)
            (True, 64)
            >>> arrays["rewards"][0] = 2.0
            >>> load_offline_dataset(arrays).digest() == a
            False
        """
        if self._digest is None:
            h = hashlib.sha256()
            for key in sorted(self._transitions.keys(True, True), key=str):
                value = self._transitions.get(key).detach().cpu().contiguous()
                h.update(f"{key}:{value.dtype}:{tuple(value.shape)}".encode())
                h.update(value.reshape(-1).view(torch.uint8).numpy())
            self._digest = h.hexdigest()
        return self._digest

    def episode_lengths(self) -> torch.Tensor:
        """Lengths of the stored episodes, in order."""
        return episode_lengths(self.transitions["episode"])

    def summary(self) -> str:
        """A short human-readable description of the dataset."""
        m = self.metadata
        lengths = self.episode_lengths()
        lines = [
            f"source            {m['source']}",
            f"transitions       {m['steps']:,}",
            f"episodes          {m['episodes']:,} (length min {int(lengths.min())}, "
            f"mean {lengths.double().mean():.1f}, max {int(lengths.max())})",
            f"observation dim   {m['observation_dim']}",
            f"action dim        {m['action_dim']}",
            f"terminations      {m['terminations']:,}",
            f"segmentation      {m['segmentation']}",
            f"dropped steps     {m['dropped_steps']:,}",
            f"return per step   {m['reward_mean']:.4f} (mean)",
        ]
        if "windows" in m:
            w = m["windows"]
            lines.append(
                f"windows (H={w['horizon']}, pad={w['pad']})  {w['windows']:,}; usable steps "
                f"{w['usable_steps']:,}/{w['steps']:,} ({100 * w['usable_steps'] / w['steps']:.1f}%), "
                f"usable episodes {w['usable_episodes']:,}/{w['episodes']:,}"
            )
        return "\n".join(lines)


# ---------------------------------------------------------------------------
# Source resolution
# ---------------------------------------------------------------------------


def resolve_d4rl_path(name: str, root: str | os.PathLike | None = None) -> Path:
    """Path of the local HDF5 file of D4RL dataset ``name``.

    Looks in ``root``, else ``$D4RL_DATASET_DIR``, else ``~/.d4rl/datasets``,
    for ``<name>.hdf5`` and for the upstream file name (e.g.
    ``maze2d-umaze-v1`` → ``maze2d-umaze-sparse-v1.hdf5``).
    """
    base = Path(root or os.environ.get("D4RL_DATASET_DIR") or Path.home() / ".d4rl" / "datasets")
    candidates = [base / f"{name}.hdf5"]
    try:
        from torchrl.data.datasets.d4rl_infos import D4RL_DATASETS

        url = D4RL_DATASETS.get(name)
        if url:
            candidates.append(base / url.rsplit("/", 1)[-1])
    except ImportError:  # pragma: no cover - torchrl moved its table
        pass
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"D4RL dataset {name!r} not found: looked for "
        + " and ".join(str(p) for p in candidates)
        + " (set D4RL_DATASET_DIR or pass root=)"
    )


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


# ---------------------------------------------------------------------------
# Readers: each returns a dict of numpy arrays in D4RL naming plus its origin
# ---------------------------------------------------------------------------


# the fields load_offline_dataset uses of a D4RL file (besides numeric ``infos/*``, kept)
D4RL_USED_KEYS = (
    *D4RL_REQUIRED_KEYS,
    "timeouts",
    "next_observations",
    *GOAL_KEYS,
    *(f"next_{k}" for k in GOAL_KEYS),
)


def read_d4rl_hdf5(path: str | os.PathLike, *, used_only: bool = False) -> dict[str, np.ndarray]:
    """Read a D4RL-format HDF5 file into a dict of arrays (``"infos/qpos"``-style keys).

    ``used_only=True`` (what :func:`load_offline_dataset` reads) reads only the fields the loader
    uses (:data:`D4RL_USED_KEYS` and the numeric ``infos/*``, which travel with the transitions);
    any other field, a string ``infos/`` field included, is not read into memory.

    Raises:
        FileNotFoundError: no such file.
        DatasetError: not an HDF5 file, or a required key is missing.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"D4RL dataset file not found: {path}")
    arrays: dict[str, np.ndarray] = {}
    present: list[str] = []
    try:
        with h5py.File(path, "r") as f:

            def visit(name, node):
                if not isinstance(node, h5py.Dataset) or name.startswith("metadata"):
                    return
                present.append(name)
                if used_only:
                    numeric_info = name.startswith("infos/") and node.dtype.kind in "biuf"
                    if name not in D4RL_USED_KEYS and not numeric_info:
                        return
                arrays[name] = node[()] if node.shape == () else node[:]

            f.visititems(visit)
    except OSError as err:
        raise DatasetError(f"{path}: not a readable HDF5 file ({err})") from err
    missing = [k for k in D4RL_REQUIRED_KEYS if k not in arrays]
    if missing:
        raise DatasetError(
            f"{path}: missing required key(s) {missing}; a D4RL file needs "
            f"{list(D4RL_REQUIRED_KEYS)} (found {sorted(present)})"
        )
    return arrays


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


# ---------------------------------------------------------------------------
# Assembly into the TED layout
# ---------------------------------------------------------------------------


def _check_finite(origin: str, key: str, value: torch.Tensor) -> None:
    if value.dtype.is_floating_point:
        bad = ~torch.isfinite(value)
        if bad.any():
            first = int(bad.reshape(bad.shape[0], -1).any(-1).nonzero()[0])
            raise DatasetError(
                f"{origin}: {key!r} holds {int(bad.sum())} NaN/Inf value(s), first at step {first}; "
                "expected finite values"
            )


def _as_tensor(origin: str, key: str, value, dtype) -> torch.Tensor:
    try:
        return torch.as_tensor(np.asarray(value)).to(dtype)
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{origin}: {key!r} cannot be read as numbers ({err})") from err


def _as_flags(origin: str, key: str, value, n: int) -> torch.Tensor:
    """A terminal / timeout column as booleans: bool, or numbers that are all 0 or 1."""
    array = np.asarray(value)
    if array.size != n:
        raise DatasetError(
            f"{origin}: {key!r} has shape {list(array.shape)}; expected [{n}] or [{n}, 1]"
        )
    array = array.reshape(n)
    if array.dtype.kind == "b":
        return torch.as_tensor(array)
    if array.dtype.kind not in "iuf":
        raise DatasetError(
            f"{origin}: {key!r} holds {array.dtype} values; expected booleans (or 0 / 1)"
        )
    bad = ~np.isin(array, (0, 1))  # NaN, 0.5, 2.0, -1 would all read as True
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            f"{origin}: {key!r} holds {int(bad.sum())} value(s) that are not 0 or 1, first "
            f"{array[first]!r} at step {first}; expected booleans"
        )
    return torch.as_tensor(array != 0)


def _assemble(
    origin: str,
    arrays: Mapping[str, Any],
    *,
    maze2d_goal: Sequence[float] | None,
    goal_radius: float,
) -> tuple[TensorDict, dict]:
    """Validate D4RL-named arrays and build the TED transition TensorDict."""
    n = None
    lengths = {}
    for key, value in arrays.items():
        if key.startswith("_"):
            continue
        shape = np.shape(value)
        lengths[key] = shape[0] if shape else None
    n = lengths.get("observations")
    if not n:
        raise DatasetError(f"{origin}: the dataset is empty (0 transitions); expected at least one")
    for key in ("actions", "rewards", "terminals", "timeouts", "next_observations"):
        if key in lengths and lengths[key] != n:
            raise DatasetError(
                f"{origin}: {key!r} has {lengths[key]} rows but 'observations' has {n}; "
                "expected one row per transition"
            )
    obs = _as_tensor(origin, "observations", arrays["observations"], torch.float32)
    act = _as_tensor(origin, "actions", arrays["actions"], torch.float32)
    rew = _as_tensor(origin, "rewards", arrays["rewards"], torch.float32)
    if obs.ndim == 1:
        obs = obs.unsqueeze(-1)
    if act.ndim == 1:
        act = act.unsqueeze(-1)
    if obs.ndim != 2 or act.ndim != 2:
        raise DatasetError(
            f"{origin}: expected 2-D 'observations' and 'actions', got shapes "
            f"{list(obs.shape)} and {list(act.shape)}"
        )
    if rew.numel() != n:
        raise DatasetError(
            f"{origin}: 'rewards' has shape {list(rew.shape)}; expected [{n}] or [{n}, 1]"
        )
    rew = rew.reshape(n)
    term = _as_flags(origin, "terminals", arrays["terminals"], n)
    trunc = (
        _as_flags(origin, "timeouts", arrays["timeouts"], n)
        if "timeouts" in arrays
        else torch.zeros(n, dtype=torch.bool)
    )
    next_obs = None
    if "next_observations" in arrays:
        next_obs = _as_tensor(
            origin, "next_observations", arrays["next_observations"], torch.float32
        )
        if next_obs.ndim == 1:
            next_obs = next_obs.unsqueeze(-1)
        if next_obs.shape != obs.shape:
            raise DatasetError(
                f"{origin}: 'next_observations' has shape {list(next_obs.shape)} but "
                f"'observations' has {list(obs.shape)}; expected the same shape"
            )
    for key, value in (("observations", obs), ("actions", act), ("rewards", rew)):
        _check_finite(origin, key, value)
    if next_obs is not None:
        _check_finite(origin, "next_observations", next_obs)

    if "episode_ends" in arrays:  # Minari: stored episode boundaries
        ends = torch.as_tensor(arrays["episode_ends"]).to(torch.bool).reshape(n) | term | trunc
    else:
        ends = term | trunc
    if maze2d_goal is not None:
        ends = goal_departures(obs[:, :2], maze2d_goal, radius=goal_radius) | term
        goal = [round(float(g), 6) for g in maze2d_goal]
        segmentation = f"maze2d goal departures (goal={goal}, radius={goal_radius})"
    else:
        segmentation = "stored episode boundaries"
    ends[-1] = True

    extras: dict[str, torch.Tensor] = {}
    for key, value in arrays.items():
        if key.startswith("infos/"):
            if np.asarray(value).dtype.kind not in "biuf":  # strings, objects: not numbers
                continue  # unused by the package: left out (read_d4rl_hdf5 does not read them)
            if lengths[key] != n:
                raise DatasetError(
                    f"{origin}: {key!r} has {lengths[key]} rows but 'observations' has {n}"
                )
            extras[("info", *key.split("/")[1:])] = torch.as_tensor(np.asarray(value))
        elif key in GOAL_KEYS or key.startswith("next_") and key[5:] in GOAL_KEYS:
            t = _as_tensor(origin, key, value, torch.float32)
            if t.dim() == 0 or t.shape[0] != n:  # [n / 2, 2 * d] would reshape silently
                raise DatasetError(
                    f"{origin}: {key!r} has shape {list(t.shape)}; expected {n} rows (one per "
                    "step of 'observations')"
                )
            t = t.reshape(n, -1)
            _check_finite(origin, key, t)
            extras[("next", key[5:]) if key.startswith("next_") else key] = t

    keep = None
    if next_obs is None:
        # observation[t + 1] is the next observation inside an episode; the
        # last step of each episode has none and is dropped.
        next_obs = torch.empty_like(obs)
        next_obs[:-1] = obs[1:]
        keep = ~ends
        if not keep.any():
            raise DatasetError(
                f"{origin}: no 'next_observations' and every episode is one step long; "
                "expected episodes of at least two steps"
            )
    episode = episode_ids_from_ends(ends)
    done_term = term & ends
    data = TensorDict(
        {
            "observation": obs,
            "action": act,
            "episode": episode,
            "next": {
                "observation": next_obs,
                "reward": rew.unsqueeze(-1),
                "terminated": done_term.unsqueeze(-1),
                "truncated": (ends & ~done_term).unsqueeze(-1),
                "done": ends.unsqueeze(-1),
            },
        },
        batch_size=[n],
    )
    for key, value in extras.items():
        data.set(key, value)
    dropped = 0
    if keep is not None:
        dropped = int((~keep).sum())
        data = data[keep]
        # The step before a dropped one now closes its episode (not by termination).
        ends = torch.ones(data.shape[0], dtype=torch.bool)
        ends[:-1] = data["episode"][1:] != data["episode"][:-1]
        data["episode"] = episode_ids_from_ends(ends)
        data["next", "done"] = ends.unsqueeze(-1)
        data["next", "terminated"] = torch.zeros_like(data["next", "done"])
        data["next", "truncated"] = ends.unsqueeze(-1).clone()
    meta = {
        "segmentation": segmentation,
        "dropped_steps": dropped,
    }
    return data, meta


def transitions_from_tensordict(data: TensorDictBase, origin: str = "TensorDict") -> dict:
    """D4RL-named arrays from TED transitions (flat ``[N]`` or a collector's ``[envs, time]``).

    Multi-dimensional batches are flattened environment by environment so each
    environment's stream stays contiguous; the last step of each row closes
    an episode.
    """
    if data.batch_dims == 0 or data.batch_size.numel() == 0:
        raise DatasetError(f"{origin}: the dataset is empty (batch size {list(data.batch_size)})")
    required = ["observation", "action", ("next", "observation"), ("next", "reward")]
    keys = data.keys(include_nested=True, leaves_only=True)
    missing = [k for k in required if k not in keys]
    if missing:
        raise DatasetError(
            f"{origin}: missing key(s) {missing}; expected TED transitions with "
            "'observation', 'action', ('next', 'observation'), ('next', 'reward') "
            "and ('next', 'terminated') / ('next', 'done')"
        )
    data = data.detach().cpu()
    if data.batch_dims > 1:
        data = data.reshape(-1, data.shape[-1])  # [rows, time]
        row_end = torch.zeros(data.shape, dtype=torch.bool)
        row_end[:, -1] = True
        data = data.reshape(-1)
        row_end = row_end.reshape(-1)
    else:
        row_end = torch.zeros(data.shape, dtype=torch.bool)
        row_end[-1] = True

    def flag(name):
        value = data.get(("next", name), None)
        return None if value is None else value.reshape(data.shape[0]).to(torch.bool)

    terminated = flag("terminated")
    done = flag("done")
    truncated = flag("truncated")
    if terminated is None:
        terminated = done if done is not None else torch.zeros(data.shape, dtype=torch.bool)
    ends = row_end.clone()
    for value in (done, truncated):
        if value is not None:
            ends |= value
    if "episode" in data.keys():
        ep = data["episode"].reshape(-1)
        ends[:-1] |= ep[1:] != ep[:-1]
    elif ("collector", "traj_ids") in keys:
        ep = data["collector", "traj_ids"].reshape(-1)
        ends[:-1] |= ep[1:] != ep[:-1]
    arrays = {
        "observations": data["observation"].numpy(),
        "actions": data["action"].numpy(),
        "rewards": data["next", "reward"].numpy(),
        "next_observations": data["next", "observation"].numpy(),
        "terminals": terminated.numpy(),
        "timeouts": (ends & ~terminated).numpy(),
        "episode_ends": ends.numpy(),
    }
    for key in GOAL_KEYS:
        if key in data.keys():
            arrays[key] = data[key].numpy()
            if ("next", key) in keys:
                arrays[f"next_{key}"] = data["next", key].numpy()
    return arrays


# ---------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------


def _read_source(source, root) -> tuple[dict, str]:
    if isinstance(source, ReplayBuffer):
        if len(source) == 0:
            raise DatasetError(f"{type(source).__name__}: the replay buffer is empty")
        return transitions_from_tensordict(
            source[:], type(source).__name__
        ), f"{type(source).__name__}"
    if isinstance(source, TensorDictBase):
        return transitions_from_tensordict(source, type(source).__name__), type(source).__name__
    if isinstance(source, Mapping):
        missing = [k for k in D4RL_REQUIRED_KEYS if k not in source]
        if missing:
            raise DatasetError(
                f"arrays: missing required key(s) {missing}; expected D4RL keys {list(D4RL_REQUIRED_KEYS)}"
            )
        return dict(source), "arrays"
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(
            f"source must be a path, 'd4rl:<name>', 'minari:<id>', a ReplayBuffer, a "
            f"TensorDict or a mapping of D4RL arrays; got {type(source).__name__}"
        )
    text = os.fspath(source)
    match = _PREFIX.match(text) if isinstance(text, str) else None
    if match and not Path(text).exists():
        prefix, name = match.group(1).lower(), match.group(2)
        if prefix == "d4rl":
            path = resolve_d4rl_path(name, root)
            return read_d4rl_hdf5(path, used_only=True), str(path)
        if prefix == "minari":
            arrays = read_minari(name, root)
            return arrays, f"minari:{name} ({arrays['_origin']})"
        if len(prefix) > 1:  # one letter would be a Windows drive
            raise DatasetError(
                f"unknown source prefix {prefix + ':'!r} in {text!r}; expected 'd4rl:<name>', "
                "'minari:<dataset_id>' or a path to a D4RL .hdf5 file or Minari data folder"
            )
    path = Path(text)
    if path.is_dir():
        arrays = read_minari(path)
        return arrays, str(path)
    return read_d4rl_hdf5(path, used_only=True), str(path)


def _to_pointmaze_frame(arrays, origin: str, maze: str, frame: str):
    from torchrl_dadp.mazes import MAZES, d4rl_maze2d_to_pointmaze, maze2d_frame_of

    if maze not in MAZES:
        raise ValueError(f"maze={maze!r}: expected one of {sorted(MAZES)}")
    if frame not in ("auto", "d4rl", "pointmaze"):
        raise ValueError(f"maze2d_frame={frame!r}: expected 'auto', 'd4rl' or 'pointmaze'")
    obs = np.asarray(arrays["observations"])
    if obs.ndim != 2 or obs.shape[-1] < 4:
        raise DatasetError(
            f"{origin}: a Maze2D dataset has observations [N, 4] (x, y, vx, vy), got {list(obs.shape)}"
        )
    found = maze2d_frame_of(arrays) if frame == "auto" else frame
    if found == "pointmaze":
        return arrays, "pointmaze (as stored)"
    return d4rl_maze2d_to_pointmaze(arrays, maze), (
        "d4rl (row, col) converted to pointmaze" + (" (detected)" if frame == "auto" else "")
    )


def load_offline_dataset(
    source,
    *,
    horizon: int | None = None,
    batch_size: int | None = None,
    pad: bool = False,
    maze2d_goal: Sequence[float] | None = None,
    goal_radius: float = 0.5,
    discount: float | None = None,
    terminal_penalty: float = 0.0,
    root: str | os.PathLike | None = None,
    prefetch: int | None = None,
    maze: str | None = None,
    maze2d_frame: str = "auto",
) -> OfflineReplayBuffer:
    """Load an offline RL dataset into a TorchRL replay buffer (TED layout, original order).

    Args:
        source: a D4RL-format ``.hdf5`` path; ``"d4rl:<name>"`` (under
            ``$D4RL_DATASET_DIR`` or ``~/.d4rl/datasets``); ``"minari:<id>"``
            (under ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``), or a
            Minari ``data`` folder; a TorchRL replay buffer or TensorDict of
            transitions; a mapping of D4RL-named arrays (what the generators return).

    Keyword Args:
        horizon (int, optional): attach a :class:`TrajectoryWindowSampler` of
            this window length; ``sample()`` then returns ``[batch_size, horizon]``.
            Without it, transitions are sampled uniformly.
        batch_size (int, optional): windows (with ``horizon``) or transitions per
            ``sample()``.
        pad (bool): window padding policy (see :mod:`torchrl_dadp.data.windows`).
        maze2d_goal: fixed evaluation goal ``(x, y)``; when given, episodes are
            re-cut at goal departures (Diffuser's Maze2D preprocessing).
        goal_radius (float): radius for ``maze2d_goal``. Defaults to ``0.5``.
        discount (float, optional): when given, adds ``"return_to_go"``
            ``[N, 1]``: the discounted return from each step to its episode's end.
        terminal_penalty (float): added to terminal rewards for ``return_to_go``
            (Diffuser: ``-100``).
        root: folder to resolve ``d4rl:`` / ``minari:`` names in.
        prefetch (int, optional): forwarded to the replay buffer.
        maze (str, optional): the Maze2D maze of a D4RL-format source (``"umaze"``, ...): its
            positions are then brought into the PointMaze frame of this package's envs
            (:func:`~torchrl_dadp.envs.d4rl_maze2d_to_pointmaze`) when they are in D4RL's
            (row, col) frame.
        maze2d_frame (str): the source's frame with ``maze``: ``"auto"`` (detected from the
            positions, :func:`~torchrl_dadp.envs.maze2d_frame_of`), ``"d4rl"`` or ``"pointmaze"``.
            ``metadata["maze2d_frame"]`` says what was done.

    Raises:
        FileNotFoundError: missing file or dataset.
        DatasetError: malformed data (missing keys, length mismatch, NaN/Inf,
            empty), unknown source prefix, or a horizon longer than every episode.

    Examples:
        >>> from tensordict import TensorDict
        >>> steps = TensorDict({
        ...     "observation": torch.arange(10.0).unsqueeze(-1),
        ...     "action": torch.zeros(10, 1),
        ...     "next": {"observation": torch.arange(1.0, 11.0).unsqueeze(-1),
        ...              "reward": torch.ones(10, 1),
        ...              "done": torch.tensor([False] * 4 + [True] + [False] * 5).unsqueeze(-1)},
        ... }, [10])
        >>> rb = load_offline_dataset(steps, horizon=3, batch_size=2)
        >>> rb.metadata["episodes"], rb.sample().shape
        (2, torch.Size([2, 3]))
    """
    arrays, origin = _read_source(source, root)
    frame_note = None
    if maze is not None:
        arrays, frame_note = _to_pointmaze_frame(arrays, origin, maze, maze2d_frame)
    data, meta = _assemble(origin, arrays, maze2d_goal=maze2d_goal, goal_radius=goal_radius)
    if discount is not None:
        data["return_to_go"] = discounted_returns(
            data["next", "reward"],
            data["episode"],
            discount=discount,
            terminated=data["next", "terminated"],
            terminal_penalty=terminal_penalty,
        )
    lengths = episode_lengths(data["episode"])
    metadata = {
        "source": origin,
        "steps": data.shape[0],
        "episodes": int(lengths.numel()),
        "observation_dim": int(data["observation"].shape[-1]),
        "action_dim": int(data["action"].shape[-1]),
        "terminations": int(data["next", "terminated"].sum()),
        "reward_mean": float(data["next", "reward"].mean()),
        **meta,
    }
    if frame_note is not None:
        metadata["maze2d_frame"] = frame_note
    if batch_size is not None and (not isinstance(batch_size, int) or batch_size < 1):
        raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
    if horizon is not None:
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {horizon!r}")
        stats = window_statistics(lengths, horizon, pad=pad)
        if stats["usable_episodes"] == 0:
            raise DatasetError(
                f"{origin}: horizon={horizon} is longer than every episode "
                f"(longest: {stats['longest_episode']} steps); use a shorter horizon"
            )
        if stats["usable_steps"] < 0.5 * stats["steps"]:
            warnings.warn(
                f"{origin}: with horizon={horizon} and pad={pad} only {stats['usable_steps']:,} of "
                f"{stats['steps']:,} steps ({100 * stats['usable_steps'] / stats['steps']:.1f}%) "
                "appear in a window; episodes shorter than the horizon are skipped",
                stacklevel=2,
            )
        metadata["windows"] = {"horizon": horizon, "pad": pad, **stats}
        sampler = TrajectoryWindowSampler(horizon, pad=pad)
        rb_batch = None if batch_size is None else batch_size * horizon
    else:
        sampler = RandomSampler()
        rb_batch = batch_size
    return OfflineReplayBuffer(
        data,
        metadata=metadata,
        sampler=sampler,
        batch_size=rb_batch,
        prefetch=prefetch,
    )
