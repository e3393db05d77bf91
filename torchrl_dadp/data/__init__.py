"""Offline data: loaders, episode segmentation, trajectory windows, normalizers, scores."""

from torchrl_dadp.data.episodes import (
    episode_ids_from_ends,
    episode_lengths,
    episode_starts,
    goal_departures,
)
from torchrl_dadp.data.errors import DatasetError
from torchrl_dadp.data.formats import (
    d4rl_arrays_from_transitions,
    write_d4rl_hdf5,
    write_minari_dataset,
)
from torchrl_dadp.data.offline import (
    OfflineReplayBuffer,
    load_offline_dataset,
    read_d4rl_hdf5,
    read_minari,
    resolve_d4rl_path,
    resolve_minari_path,
    transitions_from_tensordict,
)
from torchrl_dadp.data.returns import discounted_returns
from torchrl_dadp.data.windows import TrajectoryWindowSampler, window_statistics
from torchrl_dadp.normalization import (
    GaussianNormalizer,
    LimitsNormalizer,
    Normalization,
    fit_normalizers,
)
from torchrl_dadp.scores import (
    ReferenceScore,
    known_reference_scores,
    normalized_score,
    reference_score,
    register_reference_score,
)

__all__ = [
    "DatasetError",
    "GaussianNormalizer",
    "LimitsNormalizer",
    "Normalization",
    "OfflineReplayBuffer",
    "ReferenceScore",
    "TrajectoryWindowSampler",
    "d4rl_arrays_from_transitions",
    "discounted_returns",
    "episode_ids_from_ends",
    "episode_lengths",
    "episode_starts",
    "fit_normalizers",
    "goal_departures",
    "known_reference_scores",
    "load_offline_dataset",
    "normalized_score",
    "read_d4rl_hdf5",
    "read_minari",
    "reference_score",
    "register_reference_score",
    "resolve_d4rl_path",
    "resolve_minari_path",
    "transitions_from_tensordict",
    "window_statistics",
    "write_d4rl_hdf5",
    "write_minari_dataset",
]
