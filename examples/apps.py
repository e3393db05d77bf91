"""What the Hydra apps of ``examples/`` (``dadp/``, ``baselines/``, ``dynamics/``) do alike: the
deterministic-kernel flag read before any import, the run of one job (bad input in one line, a
sweep's job number), and the process start (threads shared by a sweep's jobs, seed, device).

An app imports it after putting ``examples/`` on ``sys.path``: at its top, and again inside
``main`` and ``run`` (a launcher's worker process, e.g. submitit's, unpickles ``main`` alone, so
the functions it runs must not hold this module as a global)::

    EXAMPLES = str(Path(__file__).resolve().parents[1])
    sys.path.append(EXAMPLES)
    import apps

    apps.read_deterministic_flag()
"""

from __future__ import annotations

import os
import sys


def read_deterministic_flag(argv=None) -> None:
    """``deterministic=true`` on the command line pins the CPU kernels
    (:func:`torchrl_dadp.runtime.deterministic`), which torch's libraries choose when tensordict
    is imported: read before any import of them (``TORCHRL_DADP_DETERMINISTIC=1``)."""
    argv = sys.argv[1:] if argv is None else argv
    if any(arg.lstrip("+").lower() == "deterministic=true" for arg in argv):
        os.environ.setdefault("TORCHRL_DADP_DETERMINISTIC", "1")


def sweep_job() -> int | None:
    """This run's number in its Hydra multirun (``-m``; the order of its job slot), or ``None``
    for a single run."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
        return int(HydraConfig.get().job.num)
    return None


def sweep_jobs() -> int:
    """How many jobs of this sweep share the machine (the local launcher's ``n_jobs``; 1 outside
    a sweep or on Slurm): the app's threads are divided among them."""
    from hydra.core.hydra_config import HydraConfig

    from torchrl_dadp import runtime

    return runtime.sweep_jobs(HydraConfig.get().launcher) if sweep_job() is not None else 1


def run_job(run, cfg, logger_name: str) -> None:
    """An app's ``main``: ``run(cfg)`` through :func:`torchrl_dadp.runtime.run_app` (bad input
    ends the run with one line naming it and exit status 2; in a sweep, in the job's log, and the
    sweep goes on)."""
    import logging

    from torchrl_dadp.runtime import run_app

    run_app(run, cfg, job=sweep_job(), logger=logging.getLogger(logger_name))


def start(cfg):
    """The process settings of an app config (:func:`torchrl_dadp.runtime.start_process`):
    ``threads`` (divided among the sweep's jobs on this machine), ``seed``, ``device``,
    ``keep_freed_memory`` and ``deterministic``; returns the device."""
    from torchrl_dadp.runtime import start_process

    return start_process(
        threads=cfg.threads,
        jobs=sweep_jobs(),
        seed=cfg.seed,
        device=cfg.get("device", "cpu"),
        keep_memory=cfg.get("keep_freed_memory", True),
        deterministic_kernels=cfg.get("deterministic", False),
    )
