"""Run a command while a long job is stopped, so the two never share the cores.

    python benchmarks/paused.py --pid PID [--log pauses.jsonl] -- python benchmarks/scaling.py ...

A training job whose wall clock is reported must not share the CPUs with anything (two torch
processes on 2 cores slow each other's small ops many times over). To measure one of its snapshots
while it runs, this sends SIGSTOP to ``PID`` and every process below it (read from ``/proc``), runs
the command, then sends SIGCONT to the same processes, even when the command fails or is
interrupted. Each pause is appended to ``--log`` as one JSON line (start, end, seconds, the command,
its exit status, the processes stopped), so the job's running time is its wall clock less the
logged pauses. Exits with the command's status.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def descendants(pid: int) -> list[int]:
    """``pid`` and every live process below it (Linux ``/proc``), parents first."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # ended meanwhile
            continue
        # the command name may hold spaces and parentheses: the fields after its last ")"
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop(0)
        out.append(p)
        todo.extend(sorted(children.get(p, [])))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pid", type=int, required=True, help="the job's top process")
    parser.add_argument(
        "--log", type=Path, default=None, help="append each pause here (JSON lines)"
    )
    parser.add_argument("command", nargs=argparse.REMAINDER)
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command (python benchmarks/paused.py --pid PID -- CMD ...)")
    if not Path(f"/proc/{args.pid}").exists():
        parser.error(f"--pid {args.pid}: no such process")
    stopped = [p for p in descendants(args.pid) if p != os.getpid()]
    start = time.time()
    for p in stopped:
        try:
            os.kill(p, signal.SIGSTOP)
        except ProcessLookupError:
            pass
    status = 1
    try:
        status = subprocess.call(command)
    finally:
        for p in reversed(stopped):
            try:
                os.kill(p, signal.SIGCONT)
            except ProcessLookupError:
                pass
        end = time.time()
        if args.log is not None:
            entry = {
                "start": start,
                "end": end,
                "seconds": round(end - start, 3),
                "command": command,
                "status": status,
                "stopped": stopped,
            }
            with args.log.open("a") as f:
                f.write(json.dumps(entry) + "\n")
        print(f"paused {len(stopped)} processes for {end - start:.1f} s", file=sys.stderr)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
