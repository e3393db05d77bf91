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
    apps.register_launchers()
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


# submitit_local's time limit: the longest job of the tables on a CPU (docs/tables.md, ~110 min)
# with room; the plugin's own is 60 min, so such a job would be signalled and requeued mid-run
LOCAL_TIMEOUT_MIN = 240


def register_launchers() -> None:
    """``hydra/launcher=submitit_local`` as the submitit plugin defines it but with a time limit
    of :data:`LOCAL_TIMEOUT_MIN` minutes (submitit's local executor sends SIGUSR2 30 s before
    it: the job is requeued and resumes from its stage checkpoints). Called by each app before
    Hydra composes; without the plugin, nothing."""
    from dataclasses import dataclass

    from hydra.core.config_store import ConfigStore
    from hydra.core.plugins import Plugins

    # Hydra runs every plugin's module once, when it first looks for plugins (the plugin's own
    # entry is stored then): look now, so that the entry below replaces it for good
    Plugins.instance()
    try:
        from hydra_plugins.hydra_submitit_launcher.config import LocalQueueConf
    except ImportError:
        return

    @dataclass
    class SubmititLocal(LocalQueueConf):
        timeout_min: int = LOCAL_TIMEOUT_MIN

    ConfigStore.instance().store(
        group="hydra/launcher",
        name="submitit_local",
        node=SubmititLocal,
        provider="submitit_launcher",
    )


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
    from torchrl_dadp import runtime

    job = launcher()
    return runtime.sweep_jobs(job) if job is not None else 1


def run_job(run, cfg, logger_name: str) -> None:
    """An app's ``main``: ``run(cfg)`` through :func:`torchrl_dadp.runtime.run_app` (bad input
    ends the run with one line naming it and exit status 2; in a sweep, in the job's log, and the
    sweep goes on)."""
    import logging

    from torchrl_dadp.runtime import run_app

    run_app(run, cfg, job=sweep_job(), logger=logging.getLogger(logger_name))


def launcher():
    """This job's Hydra launcher config (``None`` outside a sweep)."""
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.get().launcher if sweep_job() is not None else None


def start(cfg):
    """The process settings of an app config (:func:`torchrl_dadp.runtime.start_process`):
    ``threads`` (``null``: the CPUs the job was allotted, :func:`~torchrl_dadp.runtime.job_threads`;
    divided among the sweep's jobs on this machine), ``seed``, ``device``, ``keep_freed_memory``
    and ``deterministic``; returns the device."""
    from torchrl_dadp.runtime import job_threads, start_process

    return start_process(
        threads=job_threads(cfg.threads, launcher()),
        jobs=sweep_jobs(),
        seed=cfg.seed,
        device=cfg.get("device", "cpu"),
        keep_memory=cfg.get("keep_freed_memory", True),
        deterministic_kernels=cfg.get("deterministic", False),
    )
