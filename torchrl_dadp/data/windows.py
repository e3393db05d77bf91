"""Fixed-horizon trajectory windows (paper §3.2, App. C.1; Diffuser's ``SequenceDataset``).

:class:`TrajectoryWindowSampler` is a :class:`~torchrl.data.SliceSampler`
that returns ``[batch, horizon]`` windows (``output_layout="batch_time"``),
never crossing an episode end, with this policy:

* **Uniform over windows.** A window is a pair (episode, start). TorchRL's
  SliceSampler draws episodes uniformly, which over-weights short episodes;
  here episodes are drawn in proportion to their number of admissible
  starts, so every window is equally likely, as in Diffuser.
* **``pad=False`` (default; Diffuser's Maze2D ``use_padding=False``).** Starts
  ``0 … len − horizon``; episodes shorter than the horizon yield no window.
  How many steps that leaves usable is reported by :func:`window_statistics`
  (and by :func:`~torchrl_dadp.data.load_offline_dataset`, which warns when
  fewer than half of the steps are usable) instead of TorchRL's silent drop.
* **``pad=True`` (Diffuser's locomotion ``use_padding=True``).** Starts
  ``0 … len − 1``; a window running past its episode end is padded by
  repeating the episode's last step, and ``("collector", "mask")`` is False on
  the padded steps (losses must weight them zero; fit normalizers with it).
  Diffuser pads with zeros instead; masked steps carry no loss either way.

Inside a window ``observation[t + 1] == ("next", "observation")[t]`` on every
valid step, since windows never cross an episode.

The sampler overrides ``SliceSampler.sample`` only to choose the episodes
(it passes ``traj_idx`` to SliceSampler's own slicing); those hooks are
private in torchrl 0.15, hence the ``torchrl<0.16`` pin in ``setup.py``, and
the tests check the behaviour.
"""

from __future__ import annotations

from typing import Literal

import torch
from torchrl.data import SliceSampler

__all__ = ["TrajectoryWindowSampler", "window_statistics"]

MASK_KEY = ("collector", "mask")


def window_statistics(lengths: torch.Tensor, horizon: int, *, pad: bool = False) -> dict:
    """Counts of episodes, steps and windows that a window policy can use.

    Args:
        lengths (Tensor): episode lengths.
        horizon (int): window length.

    Keyword Args:
        pad (bool): the padding policy of :class:`TrajectoryWindowSampler`.

    Returns:
        dict with ``episodes``, ``usable_episodes`` (episodes at least
        ``horizon`` long, whose windows are never padded), ``steps``,
        ``usable_steps`` (steps that appear in some window), ``windows``
        (admissible (episode, start) pairs), ``longest_episode``.

    Examples:
        >>> stats = window_statistics(torch.tensor([10, 3, 5]), 4)
        >>> stats["windows"], stats["usable_steps"], stats["steps"]
        (9, 15, 18)
        >>> window_statistics(torch.tensor([10, 3, 5]), 4, pad=True)["windows"]
        18
    """
    lengths = lengths.to(torch.int64)
    long_enough = lengths >= horizon
    if pad:
        windows = int(lengths.sum())
        usable_steps = int(lengths.sum())
    else:
        windows = int((lengths - horizon + 1).clamp_min(0).sum())
        usable_steps = int(lengths[long_enough].sum())
    return {
        "episodes": int(lengths.numel()),
        "usable_episodes": int(long_enough.sum()),
        "steps": int(lengths.sum()),
        "usable_steps": usable_steps,
        "windows": windows,
        "longest_episode": int(lengths.max()) if lengths.numel() else 0,
    }


class TrajectoryWindowSampler(SliceSampler):
    """Samples ``[batch, horizon]`` windows inside episodes, uniformly over windows.

    The replay buffer's batch size counts steps: ``batch_size = num_windows * horizon``.

    Args:
        horizon (int): window length.

    Keyword Args:
        pad (bool): allow windows that run past the episode end (padded,
            masked). Defaults to ``False``.
        weighting (str): ``"window"`` (uniform over windows, default) or
            ``"episode"`` (TorchRL's uniform over episodes).
        traj_key (NestedKey): episode-id key of the storage. Defaults to ``"episode"``.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> episode = torch.tensor([0] * 6 + [1] * 2 + [2] * 8)
        >>> td = TensorDict({"step": torch.arange(16), "episode": episode}, [16])
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(16),
        ...     sampler=TrajectoryWindowSampler(4), batch_size=3 * 4)
        >>> _ = rb.extend(td)
        >>> batch = rb.sample()
        >>> batch.shape
        torch.Size([3, 4])
        >>> bool((batch["step"].diff(dim=1) == 1).all())
        True
    """

    def __init__(
        self,
        horizon: int,
        *,
        pad: bool = False,
        weighting: Literal["window", "episode"] = "window",
        traj_key="episode",
    ):
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {horizon!r}")
        if weighting not in ("window", "episode"):
            raise ValueError(f"weighting must be 'window' or 'episode', got {weighting!r}")
        super().__init__(
            slice_len=horizon,
            traj_key=traj_key,
            strict_length=not pad,
            span=(False, True) if pad else False,
            output_layout="batch_time",
            cache_values=True,
        )
        self.horizon = horizon
        self.pad = pad
        self.weighting = weighting
        self._weights_cache = None

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(horizon={self.horizon}, pad={self.pad}, "
            f"weighting={self.weighting!r})"
        )

    def _admissible(self, start_idx, stop_idx, lengths):
        """Episodes that can hold a window, and the draw weight of each."""
        cache = self._weights_cache
        if cache is not None and cache[0] is lengths:
            return cache[1]
        if self.pad:
            keep = lengths > 0
            counts = lengths[keep]
        else:
            keep = lengths >= self.horizon
            counts = lengths[keep] - self.horizon + 1
        if not keep.any():
            raise RuntimeError(
                f"no episode is at least horizon={self.horizon} steps long "
                f"(longest: {int(lengths.max()) if lengths.numel() else 0})"
            )
        weights = (
            counts.to(torch.float64)
            if self.weighting == "window"
            else torch.ones(counts.shape, dtype=torch.float64)
        )
        result = (start_idx[keep], stop_idx[keep], lengths[keep], weights)
        self._weights_cache = (lengths, result)
        return result

    def sample(self, storage, batch_size: int):
        """``SliceSampler.sample`` with the episode drawn by window count (``weighting``); the
        base sampler's batch-size multiplier and short-batch warning are kept."""
        if self._batch_size_multiplier is not None:
            batch_size = batch_size * self._batch_size_multiplier
        start_idx, stop_idx, lengths = self._get_stop_and_length(storage)
        if start_idx.shape[1] != storage.ndim:
            raise RuntimeError(
                f"expected a {storage.ndim}-dimensional end-of-episode signal, got "
                f"{start_idx.shape[1]} dimensions"
            )
        start_idx, stop_idx, lengths, weights = self._admissible(start_idx, stop_idx, lengths)
        seq_length, num_slices = self._adjusted_batch_size(batch_size)
        traj_idx = torch.multinomial(weights, num_slices, replacement=True, generator=self._rng)
        result = self._sample_slices(
            lengths,
            start_idx,
            stop_idx,
            seq_length,
            num_slices,
            storage_length=storage.shape[0],
            traj_idx=traj_idx,
            storage=storage,
        )
        self._warn_if_short_batch(result[0], batch_size)
        return result
