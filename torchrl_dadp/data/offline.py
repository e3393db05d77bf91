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
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers import RandomSampler, TensorStorage

from torchrl_dadp.data.episodes import episode_lengths
from torchrl_dadp.data.errors import DatasetError
from torchrl_dadp.data.readers.d4rl import (
    D4RL_REQUIRED_KEYS,
    D4RL_USED_KEYS,
    read_d4rl_hdf5,
    resolve_d4rl_path,
)
from torchrl_dadp.data.readers.minari import read_minari, resolve_minari_path
from torchrl_dadp.data.returns import discounted_returns
from torchrl_dadp.data.transitions import assemble_transitions, transitions_from_tensordict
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
        pad (bool): window padding policy (see ``torchrl_dadp.data.windows``).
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
    data, meta = assemble_transitions(
        origin, arrays, maze2d_goal=maze2d_goal, goal_radius=goal_radius
    )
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
