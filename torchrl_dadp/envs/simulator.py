"""The simulator version behind the reference scores and the shipped planners' cards.

MuJoCo changes can move an env's dynamics, hence its returns: the references of our PointMaze envs
(``assets/maze2d_reference_scores.json``) and every card's scores hold for the ``mujoco`` they were
measured with. ``SIMULATOR`` records it (the test suite recomputes the U-Maze references to the
last digit with it); :func:`check_simulator`, called by the env factories, warns once per process
when another ``mujoco`` runs.
"""

from __future__ import annotations

import warnings

from torchrl_dadp.scores import SIMULATOR

__all__ = ["SIMULATOR", "check_simulator", "simulator_versions"]


_warned = False


def simulator_versions() -> dict[str, str | None]:
    """The installed simulator's version (``None`` when it is not installed)."""
    try:
        import mujoco
    except ImportError:
        return {"mujoco": None}
    return {"mujoco": getattr(mujoco, "__version__", None)}


def check_simulator() -> bool:
    """Warn once when the installed ``mujoco`` is another major.minor release than
    ``SIMULATOR``'s; returns whether it matches."""
    global _warned
    have = simulator_versions()["mujoco"]
    want = SIMULATOR["mujoco"]
    same = have is not None and have.split(".")[:2] == want.split(".")[:2]
    if not same and not _warned:
        _warned = True
        warnings.warn(
            f"mujoco {have} is installed; the reference scores and the shipped planners' cards "
            f"were measured with mujoco {want}: scores may differ (pip install "
            f"'mujoco=={want}' to reproduce them)",
            UserWarning,
            stacklevel=3,
        )
    return same
