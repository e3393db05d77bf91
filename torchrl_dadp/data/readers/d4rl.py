"""D4RL files: ``"d4rl:<name>"`` resolved to the upstream file, read with h5py (not
:class:`~torchrl.data.datasets.D4RLExperienceReplay`, which drops the last transition and zeroes
``("next", "observation")`` at every done); the writer is :mod:`torchrl_dadp.data.formats`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from torchrl_dadp.data.errors import DatasetError

D4RL_REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals")


GOAL_KEYS = ("desired_goal", "achieved_goal")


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
    uses (``D4RL_USED_KEYS`` and the numeric ``infos/*``, which travel with the transitions);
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
