"""Readers of the offline formats, beside their writers (:mod:`torchrl_dadp.data.formats`)."""

from torchrl_dadp.data.readers.d4rl import (
    D4RL_REQUIRED_KEYS,
    D4RL_USED_KEYS,
    read_d4rl_hdf5,
    resolve_d4rl_path,
)
from torchrl_dadp.data.readers.minari import read_minari, resolve_minari_path

__all__ = [
    "D4RL_REQUIRED_KEYS",
    "D4RL_USED_KEYS",
    "read_d4rl_hdf5",
    "read_minari",
    "resolve_d4rl_path",
    "resolve_minari_path",
]
