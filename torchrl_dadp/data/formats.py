"""Writers for the two offline-data formats the loaders read: D4RL HDF5 and Minari.

Both write atomically: the data goes to a temporary sibling first and is
renamed into place only when complete, so an interrupted or failed write
leaves no partial file behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_dadp.files import atomic_path, publish_folder

__all__ = ["write_d4rl_hdf5", "write_minari_dataset", "atomic_path", "d4rl_arrays_from_transitions"]


def d4rl_arrays_from_transitions(data) -> dict[str, np.ndarray]:
    """D4RL-format arrays of TED transitions ``[N]`` as :func:`load_offline_dataset` stores them.

    Every episode end that is not a termination becomes a ``timeouts`` flag, so
    the file re-loads with the same episodes.
    """
    arrays = {
        "observations": data["observation"].numpy(),
        "actions": data["action"].numpy(),
        "rewards": data["next", "reward"].reshape(-1).numpy(),
        "next_observations": data["next", "observation"].numpy(),
        "terminals": data["next", "terminated"].reshape(-1).numpy(),
        "timeouts": (data["next", "done"] & ~data["next", "terminated"]).reshape(-1).numpy(),
    }
    for key in ("desired_goal", "achieved_goal"):
        if key in data.keys():
            arrays[key] = data[key].numpy()
            if ("next", key) in data.keys(include_nested=True):
                arrays[f"next_{key}"] = data["next", key].numpy()
    if "info" in data.keys():
        for key, value in data["info"].items(include_nested=True, leaves_only=True):
            name = "/".join(key) if isinstance(key, tuple) else key
            arrays[f"infos/{name}"] = value.numpy()
    return arrays


def write_d4rl_hdf5(
    path: str | os.PathLike,
    arrays: Mapping[str, np.ndarray],
    *,
    metadata: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    compression: str | None = "gzip",
) -> Path:
    """Write a D4RL-format HDF5 file.

    Args:
        path: destination ``.hdf5``.
        arrays: D4RL keys (``observations``, ``actions``, ``rewards``,
            ``terminals``, ``timeouts``, optional ``next_observations``,
            ``infos/<name>``); a ``/`` in a key makes an HDF5 group.

    Keyword Args:
        metadata: scalars or strings stored under ``metadata/<key>``.
        overwrite (bool): replace an existing file. Defaults to ``False``.
        compression: h5py compression. Defaults to ``"gzip"`` (as D4RL's files).

    Returns:
        The written path.
    """
    import h5py

    path = Path(path)
    with atomic_path(path, overwrite=overwrite) as tmp:
        with h5py.File(tmp, "w") as f:
            for key, value in arrays.items():
                value = np.asarray(value)
                f.create_dataset(key, data=value, compression=compression if value.ndim else None)
            for key, value in (metadata or {}).items():
                if isinstance(value, str):
                    value = np.bytes_(value)
                f.create_dataset(f"metadata/{key}", data=value)
    return path


def write_minari_dataset(
    dataset_id: str,
    episodes: Sequence[Mapping[str, Any]],
    *,
    root: str | os.PathLike,
    env=None,
    observation_space=None,
    action_space=None,
    algorithm_name: str | None = None,
    author: str | None = None,
    description: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a Minari dataset with ``minari.create_dataset_from_buffers`` (no jax needed).

    Args:
        dataset_id: e.g. ``"torchrl_dadp/pointmaze/umaze-v0"``.
        episodes: one mapping per episode with ``observations`` (``T + 1``
            rows, or a dict of such arrays), ``actions``, ``rewards``,
            ``terminations``, ``truncations`` (``T`` rows) and optional
            ``infos`` (dict of ``T + 1``-row arrays).

    Keyword Args:
        root: the datasets root (what ``MINARI_DATASETS_PATH`` would be).
        env: env id / spec / instance recorded in the metadata; without it
            ``observation_space`` and ``action_space`` are required.
        overwrite (bool): replace an existing dataset. Defaults to ``False``.

    The dataset is written into a staging folder beside it, flushed to disk, then swapped in
    (``torchrl_dadp.files.publish_folder``): an interrupted write leaves the old dataset
    whole and readable, and the old one is removed only once the new one is in place.

    Returns:
        The dataset's ``data`` folder.
    """
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    root = Path(root).resolve()
    final = root / dataset_id
    if final.exists() and not overwrite:
        raise FileExistsError(f"{final} exists; pass overwrite=True to replace it")
    if not episodes:
        raise ValueError(f"cannot write Minari dataset {dataset_id!r} without episodes")
    root.mkdir(parents=True, exist_ok=True)
    buffers = [
        EpisodeBuffer(
            id=i,
            observations=ep["observations"],
            actions=np.asarray(ep["actions"]),
            rewards=list(np.asarray(ep["rewards"], dtype=np.float64).reshape(-1)),
            terminations=list(np.asarray(ep["terminations"], dtype=bool).reshape(-1)),
            truncations=list(np.asarray(ep["truncations"], dtype=bool).reshape(-1)),
            infos=ep.get("infos") or {},
        )
        for i, ep in enumerate(episodes)
    ]
    staging = Path(tempfile.mkdtemp(prefix=".minari-", dir=root))
    previous = os.environ.get("MINARI_DATASETS_PATH")
    try:
        os.environ["MINARI_DATASETS_PATH"] = str(staging)
        with warnings.catch_warnings():
            # minari nags about missing author/e-mail/eval_env metadata.
            warnings.filterwarnings("ignore", category=UserWarning, module="minari")
            minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=buffers,
                env=env,
                observation_space=observation_space,
                action_space=action_space,
                algorithm_name=algorithm_name,
                author=author,
                description=description,
            )
        # Namespace metadata files of the staging tree come along where missing.
        for meta in staging.rglob("namespace_metadata.json"):
            target = root / meta.relative_to(staging)
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(meta, target)
        # synced, then swapped in: an interrupted write leaves the old dataset whole
        publish_folder(staging / dataset_id, final)
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
        shutil.rmtree(staging, ignore_errors=True)
    return final / "data"
