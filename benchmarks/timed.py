"""Run a command and report its wall clock with what the machine's CPUs did meanwhile.

    python benchmarks/timed.py [--json OUT.json] [--every 30] -- bash sota-check/table2_mini.sh

On a virtual machine the host can take CPU time from the guest ("steal": the hypervisor ran
someone else while this machine had work), so the same script takes longer in one hour than in
the next with nothing else running here. A wall clock compared against another day's is only
meaningful beside that share. This samples ``/proc/stat`` (Linux) every ``--every`` seconds while
the command runs and prints, at the end, the wall clock, the command's exit status and the
shares of all CPU time over the run: user, system, idle, iowait and steal (over the whole run and
the highest of any interval). ``--json`` writes them, with every sample, to a file.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

FIELDS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")


def cpu_times() -> list[int]:
    """The machine's CPU time per state since boot, in clock ticks (``/proc/stat``'s ``cpu``)."""
    with open("/proc/stat") as f:
        parts = f.readline().split()
    if parts[0] != "cpu":
        raise RuntimeError("/proc/stat: no aggregate 'cpu' line")
    return [int(x) for x in parts[1 : 1 + len(FIELDS)]]


def shares(a: list[int], b: list[int]) -> dict[str, float]:
    """Each state's share (%) of the CPU time between samples ``a`` and ``b``."""
    d = [y - x for x, y in zip(a, b)]
    total = sum(d) or 1
    out = {name: 100 * d[FIELDS.index(name)] / total for name in FIELDS}
    out["user"] += out.pop("nice")
    out["system"] += out.pop("irq") + out.pop("softirq")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--every", type=float, default=30.0, help="seconds between samples")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("command", nargs=argparse.REMAINDER)
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command (python benchmarks/timed.py -- CMD ...)")
    if not os.path.exists("/proc/stat"):
        parser.error("needs Linux's /proc/stat")
    samples = [(time.time(), cpu_times())]
    t0 = time.perf_counter()
    proc = subprocess.Popen(command)
    while True:
        try:
            rc = proc.wait(timeout=args.every)
            break
        except subprocess.TimeoutExpired:
            samples.append((time.time(), cpu_times()))
    wall = time.perf_counter() - t0
    samples.append((time.time(), cpu_times()))
    run = shares(samples[0][1], samples[-1][1])
    worst = max(shares(a[1], b[1])["steal"] for a, b in zip(samples, samples[1:]))
    print(
        f"timed: exit {rc} after {wall:.0f} s ({wall / 60:.1f} min); CPU time over the run: "
        + ", ".join(f"{k} {v:.1f} %" for k, v in run.items())
        + f"; steal at most {worst:.1f} % in any {args.every:.0f} s",
        file=sys.stderr,
    )
    if args.json is not None:
        record = {
            "command": command,
            "exit": rc,
            "wall_s": wall,
            "cpus": os.cpu_count(),
            "shares": run,
            "max_interval_steal": worst,
            "samples": [{"time": t, **dict(zip(FIELDS, v))} for t, v in samples],
        }
        tmp = args.json.with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=1))
        os.replace(tmp, args.json)
    return rc


if __name__ == "__main__":
    sys.exit(main())
