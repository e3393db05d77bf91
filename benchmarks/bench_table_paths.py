"""A whole table script through the two ways sota-check has run its jobs, at one commit: the
script itself (its Hydra sweeps, ``common.sh``) and the spawner it replaced (one ``python APP``
process per job, ``JOBS`` at a time in the script's order, the tables collected once its jobs
have ended), into two run folders of one clone.

    python benchmarks/bench_table_paths.py sota-check/mini.sh --out DIR [--at-once]
        [--set THREADS=1 --set STEPS=4000 ...] [--order sweep spawner]

The spawner's jobs are the script's own: the script runs once dry (a ``python`` on PATH records
its app and ``collect.py`` calls, as ``test/test_sota_check.py`` does), every sweep is expanded as
Hydra's basic sweeper expands it, and each job becomes ``python APP <its overrides>
hydra.run.dir=<the sweep's folder of that job>`` (the launcher's overrides dropped; threads as
``common.sh`` gave the spawner: ``THREADS``, else CPUs // ``JOBS`` when ``JOBS`` > 1). Every
dataset the jobs read is generated before the clock starts, once, for both paths.

A virtual machine's speed drifts by up to 2x between hours, so ``--at-once`` starts both paths
at the same moment, each on its share of the machine (give ``THREADS`` = CPUs / 2: both at once
must not oversubscribe the cores): both see the same host. Without it the paths run one after
the other in ``--order``. Printed and written to ``DIR/summary.json`` / ``summary.md``: each
path's wall clock and exit status, their ratio, the CPU shares of the machine over the run
(``/proc/stat``: user, system, idle, iowait, steal), every job's time on the spawner, and whether
every job's scores (every ``score*`` number of its ``results*.json``) are equal on both paths.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
APPS = ("examples/dadp/dadp.py", "examples/baselines/offline.py", "examples/sac/sac.py")
# the recorder: app, collect.py, benchmark and pretrained-CLI calls are written down (with the
# SAC_RUN_* / TORCHRL_DADP_* variables they ran with); every other python call runs
SHIM = f"""#!{sys.executable}
import json, os, sys
args = sys.argv[1:]
if args and (
    args[0].startswith(("examples/", "benchmarks/"))
    or args[0] == "sota-check/collect.py"
    or args[:2] == ["-m", "torchrl_dadp.pretrained"]
):
    env = {{k: v for k, v in os.environ.items() if k.startswith(("SAC_RUN_", "TORCHRL_DADP_"))}}
    with open(os.environ["BENCH_CALLS"], "a") as f:
        f.write(json.dumps({{"args": args, "env": env}}) + "\\n")
    sys.exit(0)
os.execv(sys.executable, [sys.executable, *args])
"""


def _timed():
    spec = importlib.util.spec_from_file_location("timed", ROOT / "benchmarks" / "timed.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def script_env(settings: dict, path_dir: Path) -> dict:
    """The environment a path runs the script (or records it) in: ``settings``, and its own run
    and results folders."""
    return {
        **os.environ,
        "PYTHONUNBUFFERED": "1",
        "MPLBACKEND": "Agg",
        **settings,
        "RUNS": str(path_dir / "runs"),
        "RESULTS": str(path_dir / "results"),
    }


def record_calls(
    script: Path, env: dict, work: Path, *args: str, timeout: float | None = None
) -> tuple[list[dict], str]:
    """The app, ``collect.py`` and pretrained-CLI calls ``bash script args...`` makes in ``env``,
    in order (``{"args": argv, "env": its SAC_RUN_* / TORCHRL_DADP_* variables}``), nothing
    trained; and the script's stderr."""
    bin_dir = work / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    (bin_dir / "python").write_text(SHIM)
    (bin_dir / "python").chmod(0o755)
    calls = work / "calls.jsonl"
    calls.unlink(missing_ok=True)
    env = {**env, "PATH": f"{bin_dir}{os.pathsep}{env['PATH']}", "BENCH_CALLS": str(calls)}
    done = subprocess.run(
        ["bash", str(script), *args], env=env, capture_output=True, text=True, timeout=timeout
    )
    if done.returncode:
        raise RuntimeError(f"{script}: the dry run failed:\n{done.stderr[-3000:]}")
    lines = calls.read_text().splitlines() if calls.exists() else []
    return [json.loads(line) for line in lines], done.stderr


def expand(args: list[str]) -> list[list[str]]:
    """The jobs of one app call: its sweep (``-m``) expanded as Hydra's basic sweeper does (every
    combination of the comma lists), each as ``[app, *overrides]``; a single run as it is."""
    if "-m" not in args:
        return [list(args)]
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    overrides = OverridesParser.create().parse_overrides([a for a in args[1:] if a != "-m"])
    return [
        [args[0], *job] for batch in BasicSweeper.split_arguments(overrides, None) for job in batch
    ]


def compose(app: str, overrides: list[str], env: dict, hydra: bool = False):
    """``app``'s config under ``overrides`` as the app receives it (with Hydra's own section, set
    as the running job's, when ``hydra``), resolved in ``env``'s ``SAC_RUN_*`` variables."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.hydra_config import HydraConfig

    if Path(app).parent.name == "dadp":  # its planner sections: a structured config it registers
        sys.path.insert(0, str(ROOT / "examples" / "dadp"))
        import utils

        utils.register_planner_schema()
    saved = dict(os.environ)
    os.environ.update(env)
    try:
        with initialize_config_dir(str(ROOT / Path(app).parent), version_base="1.3"):
            cfg = hydra_compose("config", overrides=overrides, return_hydra_config=hydra)
            if hydra:
                HydraConfig.instance().set_config(cfg)
            return cfg
    finally:
        os.environ.clear()
        os.environ.update(saved)


def spawner_job(job: list[str], env: dict) -> list[str]:
    """The spawner's command line of one sweep job: ``python APP`` with the job's overrides, the
    launcher's dropped, ``hydra.sweep.dir=D`` replaced by ``hydra.run.dir=D/<the job's subdir>``
    (the folder the sweep gives that job)."""
    app, overrides = job[0], job[1:]
    sweep_dir = [o.split("=", 1)[1] for o in overrides if o.startswith("hydra.sweep.dir=")]
    kept = [
        o
        for o in overrides
        if not o.startswith(("hydra/launcher=", "hydra.launcher.", "hydra.sweep.dir="))
    ]
    if not sweep_dir:
        return ["python", app, *kept]
    subdir = compose(app, kept, env, hydra=True).hydra.sweep.subdir
    return ["python", app, *kept, f"hydra.run.dir={sweep_dir[-1]}/{subdir}"]


def spawner_plan(calls: list[dict], settings: dict) -> list[tuple[str, list[str], dict]]:
    """The spawner's steps for the recorded ``calls``: ``("job", argv, env)`` for every job of
    every app call, ``("step", argv, env)`` for every other call (``collect.py``: it runs once
    the jobs before it have ended). Jobs at ``JOBS`` > 1 without ``THREADS`` get CPUs // ``JOBS``
    threads, as the spawner gave them."""
    jobs = int(settings.get("JOBS", "1"))
    threads = settings.get("THREADS") or (
        str(max(1, (os.cpu_count() or 1) // jobs)) if jobs > 1 else None
    )
    plan = []
    for call in calls:
        args = call["args"]
        env = {k: v for k, v in call["env"].items() if not k.startswith("TORCHRL_DADP_")}
        if threads:  # the spawner's jobs share no job slots: their threads are set here
            env["OMP_NUM_THREADS"] = threads
        if args[0] in APPS:
            for job in expand(args):
                argv = spawner_job(job, call["env"])
                if threads and not any(a.startswith("threads=") for a in argv):
                    argv.append(f"threads={threads}")
                plan.append(("job", argv, env))
        else:
            plan.append(("step", ["python", *args], env))
    return plan


def run_spawner(plan, jobs: int, env: dict, record: dict, log=None) -> None:
    """The spawner: the plan's jobs in order, at most ``jobs`` at once (each job's output in
    ``spawner.log`` of its run folder); a step after every job before it has ended (its output
    to ``log``). ``record``: the path's exit status (1 when a job or step failed) and every job's
    command, status and seconds."""
    record["jobs"], status = [], 0
    running: list[tuple[subprocess.Popen, dict]] = []

    def reap(block: bool) -> None:
        nonlocal status
        while running and (block or any(p.poll() is not None for p, _ in running)):
            for proc, rec in list(running):
                if proc.poll() is not None:
                    rec["seconds"] = time.perf_counter() - rec.pop("t0")
                    rec["status"] = proc.returncode
                    status |= proc.returncode != 0
                    running.remove((proc, rec))
            time.sleep(0.2)

    for kind, argv, extra in plan:
        if kind == "step":
            reap(block=True)
            done = subprocess.run(argv, cwd=ROOT, env={**env, **extra}, stdout=log, stderr=log)
            status |= done.returncode != 0
            continue
        while len(running) >= jobs:
            reap(block=False)
            time.sleep(0.2)
        rec = {"argv": argv, "t0": time.perf_counter()}
        with open(_job_log(argv), "w") as out:
            proc = subprocess.Popen(argv, cwd=ROOT, env={**env, **extra}, stdout=out, stderr=out)
        running.append((proc, rec))
        record["jobs"].append(rec)
    reap(block=True)
    record["status"] = int(status)


def _job_log(argv: list[str]) -> Path:
    """A spawner job's output file: ``spawner.log`` in its run folder."""
    run_dir = next(a.split("=", 1)[1] for a in argv if a.startswith("hydra.run.dir="))
    path = Path(run_dir)
    path = path if path.is_absolute() else ROOT / path
    path.mkdir(parents=True, exist_ok=True)
    return path / "spawner.log"


def warm_up(plan) -> list[str]:
    """Every dataset file the plan's jobs read, generated now (once, for both paths)."""
    from torchrl_dadp.data.generate import dataset_from_config

    files = []
    for kind, argv, extra in plan:
        if kind != "job" or argv[1] == "examples/sac/sac.py":
            continue
        overrides = [a for a in argv[2:] if not a.startswith(("hydra.", "hydra/"))]
        path = str(dataset_from_config(compose(argv[1], overrides, extra), ROOT))
        if path not in files:
            files.append(path)
    return files


def scores(runs: Path) -> dict[str, float]:
    """Every ``score*`` number of every ``results*.json`` under ``runs``, by file and key path."""
    out = {}

    def walk(prefix: str, node) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(f"{prefix}.{key}", value)
        elif isinstance(node, (int, float)) and "score" in prefix.rsplit(".", 1)[-1]:
            out[prefix] = float(node)

    for path in sorted(runs.rglob("results*.json")):
        walk(str(path.relative_to(runs)), json.loads(path.read_text()))
    return out


def compare(a: dict[str, float], b: dict[str, float]) -> dict:
    """Whether two paths' scores are the same jobs' numbers: the keys on one side only and the
    values that differ."""
    differ = {
        k: (a[k], b[k])
        for k in sorted(a.keys() & b.keys())
        if not (a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])))
    }
    return {
        "compared": len(a.keys() & b.keys()),
        "only_spawner": sorted(a.keys() - b.keys()),
        "only_sweep": sorted(b.keys() - a.keys()),
        "differ": differ,
        "equal": not differ and a.keys() == b.keys() and bool(a),
    }


def tables(out: Path) -> dict[str, bool]:
    """Whether each table the spawner's steps wrote (``results/*.md``) is the sweep path's, word
    for word once each path's own folder is named alike."""
    same = {}
    for path in sorted((out / "spawner" / "results").glob("*.md")):
        other = out / "sweep" / "results" / path.name
        a = path.read_text().replace(str(out / "spawner"), "<path>")
        same[path.name] = other.exists() and a == other.read_text().replace(
            str(out / "sweep"), "<path>"
        )
    return same


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("script", type=Path, help="a sota-check table script")
    parser.add_argument("--out", type=Path, required=True, help="both paths' folders, the summary")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="the script's variables (JOBS, THREADS, SEEDS, STEPS, ...)",
    )
    parser.add_argument("--at-once", action="store_true", help="both paths at the same time")
    parser.add_argument(
        "--order", nargs=2, default=["sweep", "spawner"], choices=["sweep", "spawner"]
    )
    parser.add_argument("--every", type=float, default=30.0, help="seconds between CPU samples")
    args = parser.parse_args()
    settings = dict(s.split("=", 1) for s in args.set)
    script = args.script.resolve()
    out = args.out.resolve()
    if any((out / p).exists() for p in ("sweep", "spawner")):
        parser.error(f"--out {out}: holds an earlier run (sweep/, spawner/): give a new folder")
    timed = _timed()
    envs = {p: script_env(settings, out / p) for p in ("sweep", "spawner")}
    plan = spawner_plan(record_calls(script, envs["spawner"], out / "dry")[0], settings)
    print(f"{sum(k == 'job' for k, *_ in plan)} jobs; datasets: {warm_up(plan)}", flush=True)

    records = {p: {} for p in ("sweep", "spawner")}

    def sweep_path(record: dict) -> None:
        with open(out / "sweep.log", "w") as log:
            record["status"] = subprocess.run(
                ["bash", str(script)], cwd=ROOT, env=envs["sweep"], stdout=log, stderr=log
            ).returncode

    def spawner_path(record: dict) -> None:
        with open(out / "spawner.log", "w") as log:
            run_spawner(plan, int(settings.get("JOBS", "1")), envs["spawner"], record, log)

    for p in ("sweep", "spawner"):
        (out / p).mkdir(parents=True, exist_ok=True)  # the dry run made the spawner's
    paths = {"sweep": sweep_path, "spawner": spawner_path}
    samples = [(time.time(), timed.cpu_times())]
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(args.every):
            samples.append((time.time(), timed.cpu_times()))

    def timed_path(name: str) -> None:
        t0 = time.perf_counter()
        records[name]["started"] = time.time()
        paths[name](records[name])
        records[name]["seconds"] = time.perf_counter() - t0

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        if args.at_once:
            threads = [threading.Thread(target=timed_path, args=(p,)) for p in args.order]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        else:
            for p in args.order:
                timed_path(p)
    finally:
        stop.set()
        samples.append((time.time(), timed.cpu_times()))
    steps = [timed.shares(a[1], b[1]) for a, b in zip(samples, samples[1:])]
    same = compare(scores(out / "spawner" / "runs"), scores(out / "sweep" / "runs"))
    summary = {
        "script": str(args.script),
        "settings": settings,
        "at_once": args.at_once,
        "order": args.order,
        "paths": records,
        "ratio_sweep_spawner": records["sweep"]["seconds"] / records["spawner"]["seconds"],
        "cpu": timed.shares(samples[0][1], samples[-1][1]),
        "steal_max": max((s["steal"] for s in steps), default=0.0),
        "scores": same,
        "tables_equal": tables(out),
    }
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(out / "summary.json")
    lines = [
        f"# {args.script} on both paths ({'at once' if args.at_once else ' then '.join(args.order)})",
        "",
        f"settings: {settings}",
        "",
        "| path | wall clock | status |",
        "|---|---|---|",
        *(
            f"| {p} | {records[p]['seconds'] / 60:.1f} min ({records[p]['seconds']:.0f} s) "
            f"| {records[p]['status']} |"
            for p in ("spawner", "sweep")
        ),
        "",
        f"sweep / spawner: x{summary['ratio_sweep_spawner']:.3f}",
        "CPU time over the run: "
        + ", ".join(f"{k} {v:.1f} %" for k, v in summary["cpu"].items())
        + f"; steal at most {summary['steal_max']:.1f} % in a {args.every:g}-s interval",
        f"scores: {same['compared']} compared, equal on both paths: {same['equal']}"
        + (f"; differ: {same['differ']}" if same["differ"] else ""),
        "tables equal on both paths: "
        + (", ".join(f"{k} {v}" for k, v in summary["tables_equal"].items()) or "none written"),
        "",
        "| spawner job | seconds | status |",
        "|---|---|---|",
        *(
            f"| `{' '.join(j['argv'][1:])}` | {j.get('seconds', float('nan')):.0f} "
            f"| {j.get('status', '—')} |"
            for j in records["spawner"].get("jobs", [])
        ),
    ]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:13]))
    return int(records["sweep"]["status"] != 0 or records["spawner"]["status"] != 0)


if __name__ == "__main__":
    sys.exit(main())
