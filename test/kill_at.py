"""Run an app and SIGKILL it at one chosen point (the kill tests' helper, not a test module).

    python test/kill_at.py POINT APP [ARGS...]

POINT is one of
  update:<stage>:<n>   after update round n of the trainer whose state is ``<stage>_trainer``
  staged:<stage>:<n>   during the n-th save of that trainer state: staged, not yet published
  publish:<stage>:<n>  during the n-th save, between TorchRL's two renames: the last state moved
                       aside under a backup name, the new one not yet in its place
  write:<file>         during an atomic write of ``<file>`` (e.g. ``diffusion.pt``): its
                       temporary written in full, not yet renamed
  preempt:<stage>:<n>  after update round n of that trainer, SIGUSR2 instead of SIGKILL: the
                       signal Slurm (and submitit's local executor) sends a job before its end,
                       on which submitit requeues it; once (``KILL_AT_ONCE``: a marker file)
  stall:<stage>:<n>    after update round n of that trainer, sleep (10 min): a job that outlives
                       its time limit, signalled by the launcher itself; once (``KILL_AT_ONCE``)

The app then runs as ``python APP ARGS...`` would run it. The process dies by SIGKILL (no
cleanup, no ``finally``), as a machine that loses power or an OOM kill would end it.
``test/preempt/sitecustomize.py`` installs the point ``$KILL_AT`` in a submitit job's process
instead (the launcher starts it, not this script).
"""

from __future__ import annotations

import os
import pathlib
import runpy
import signal
import sys
import uuid


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def _first_time() -> bool:
    """Whether this point acts now: always, or once per ``KILL_AT_ONCE`` marker file."""
    marker = os.environ.get("KILL_AT_ONCE")
    if marker:
        if os.path.exists(marker):
            return False
        pathlib.Path(marker).write_text(str(os.getpid()))
    return True


def _preempt() -> None:
    if _first_time():
        os.kill(os.getpid(), signal.SIGUSR2)


def _stall() -> None:
    import time

    if _first_time():
        time.sleep(600)


def install(point: str) -> None:
    kind, *rest = point.split(":")
    if kind in ("update", "preempt", "stall"):
        stage, n = rest[0], int(rest[1])
        from torchrl_dadp.trainers import trainer as module

        original = module._OfflineTrainer.train
        act = {"update": _die, "preempt": _preempt, "stall": _stall}[kind]

        def train(self):
            if pathlib.Path(self.save_trainer_file or "").name == f"{stage}_trainer":
                self.register_op(
                    "post_steps", lambda: act() if self.collected_frames == n else None
                )
            return original(self)

        module._OfflineTrainer.train = train
    elif kind in ("staged", "publish"):
        stage, n = rest[0], int(rest[1])
        from torchrl.checkpoint import _checkpoint

        original = _checkpoint.Checkpoint._publish_path
        calls = []

        def publish(source, destination):
            if destination.name == f"{stage}_trainer":
                calls.append(destination)
                if len(calls) == n:
                    if kind == "publish" and destination.exists():  # TorchRL's first rename
                        os.replace(
                            destination,
                            destination.parent / f".{destination.name}.backup-{uuid.uuid4().hex}",
                        )
                    _die()
            return original(source, destination)

        _checkpoint.Checkpoint._publish_path = staticmethod(publish)
    elif kind == "write":
        (name,) = rest
        from torchrl_dadp import files

        original = files._fsync

        def fsync(path, *, directory=False):
            if not directory and path.name.startswith(f".{name}."):
                _die()
            return original(path, directory=directory)

        files._fsync = fsync
    else:
        raise SystemExit(f"kill_at.py: unknown point {point!r}")


if __name__ == "__main__":
    point, app, *args = sys.argv[1:]
    install(point)
    sys.argv = [app, *args]
    sys.path.insert(0, str(pathlib.Path(app).resolve().parent))
    runpy.run_path(app, run_name="__main__")
