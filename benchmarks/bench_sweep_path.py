"""The same jobs through the two ways sota-check has run them: one process per job, ``JOBS`` at a
time in one queue (the spawner that ``sota-check/common.sh`` had until the sweeps replaced it),
and ``common.sh``'s sweeps on the local (joblib) launcher (``dadp_sweep``, ``baseline_sweep``:
``JOBS=1`` one after the other in the launcher's process; ``JOBS`` > 1 both at once, their jobs
queued for the machine's job slots, ``torchrl_dadp.runtime.JobSlots``).

    python benchmarks/bench_sweep_path.py [--repeats 3] [--jobs 1 2] [--seeds 0 1]
        [--dadp-steps 300] [--baseline-steps 1000] [--out DIR]

A table script is a DADP sweep over seeds, then baseline sweeps over seeds; this runs that shape
at one commit: for every seed a DADP job (``examples/dadp/dadp.py preset=smoke task=maze2d-umaze``
at ``--dadp-steps`` diffusion updates) and a BC job (``examples/baselines/offline.py algo=bc``,
``--baseline-steps`` updates, 2 episodes) on the same 5000-step file, which a warm-up run
generates (not timed). Threads as each path sets them: the apps' own two at ``JOBS=1``; at
``JOBS=2`` one per job (the spawner passed ``threads=1``; the sweeps' apps take it from the job
slots) and ``OMP_NUM_THREADS=1``.

Each repeat times, for every ``JOBS``, both paths in alternating order (ABBA over repeats), each
into fresh run folders. Printed: the wall clock of all jobs per path (medians over repeats), the
ratio ``sweep / spawner`` and the difference per job; and whether every job's scores are equal on
both paths (the same configs, episodes and threads must give the same numbers). ``--out`` keeps
the last repeat's run folders.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DADP = ROOT / "examples" / "dadp" / "dadp.py"
BASELINES = ROOT / "examples" / "baselines" / "offline.py"


def app_args(app: str, args, cache: Path) -> list[str]:
    """One app's overrides shared by its jobs on both paths (the seed and the folder are the
    path's)."""
    common = ["task=maze2d-umaze", f"data.cache={cache}"]
    if app == "dadp":
        return [
            *common,
            f"diffusion.steps={args.dadp_steps}",
            "eval.variants=[diffuser,dadp-f]",
            "eval.check_plans=2",
        ]
    return [
        *common,
        "algo=bc",
        f"optim.steps={args.baseline_steps}",
        "optim.batch_size=64",
        "eval.episodes=2",
        "env.max_episode_steps=30",
        "checkpoint_interval=100000",
    ]


def subdir(app: str, seed: int) -> str:
    """A job's folder under the runs folder: the layout both paths write (collect.py's)."""
    return f"maze2d-umaze/seed{seed}" if app == "dadp" else f"maze2d-umaze/bc/seed{seed}"


def run_spawner(args, jobs: int, runs: Path, cache: Path) -> None:
    """The spawner's calls (``common.sh`` until the sweeps): one process per job, at most
    ``jobs`` at once in one queue (the DADP jobs first), each with ``threads=1`` and
    ``OMP_NUM_THREADS=1`` when ``jobs`` > 1; the sweeps' presets (smoke, and cpu for the
    baselines) and data size."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
    threads = []
    if jobs > 1:
        env["OMP_NUM_THREADS"], threads = "1", ["threads=1"]
    queue = [
        [
            sys.executable,
            str(DADP if app == "dadp" else BASELINES),
            "preset=smoke" if app == "dadp" else "preset=cpu",
            f"seed={seed}",
            "data.steps=5000",
            *app_args(app, args, cache),
            *threads,
            f"hydra.run.dir={runs / subdir(app, seed)}",
        ]
        for app in ("dadp", "baselines")
        for seed in args.seeds
    ]
    running: list[subprocess.Popen] = []
    while queue or running:
        while queue and len(running) < jobs:
            running.append(
                subprocess.Popen(
                    queue.pop(0),
                    cwd=ROOT,
                    env=env,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                    text=True,
                )
            )
        for proc in list(running):
            if proc.poll() is not None:
                running.remove(proc)
                if proc.returncode:
                    raise SystemExit(f"spawner job failed: {proc.args}\n{proc.stderr.read()}")
        time.sleep(0.05)


def run_sweep(args, jobs: int, runs: Path, cache: Path) -> None:
    """``sota-check/common.sh`` as a table script uses it: a DADP sweep and a baseline sweep over
    the seeds on the local launcher, ``JOBS=jobs`` (1: one after the other, in the launcher's
    process; more: both at once on the machine's job slots), then ``finish``."""
    script = runs.parent / f"{runs.name}.sh"
    script.write_text(
        "\n".join(
            [
                "PRESET=smoke",
                f'SEEDS="{" ".join(map(str, args.seeds))}"',
                f"JOBS={jobs}",
                "DATA_STEPS=5000",
                f"RUNS={runs}",
                f"RESULTS={runs / 'results'}",
                f"source {ROOT / 'sota-check' / 'common.sh'}",
                "dadp_sweep " + " ".join(shlex.quote(a) for a in app_args("dadp", args, cache)),
                "baseline_sweep "
                + " ".join(shlex.quote(a) for a in app_args("baselines", args, cache)),
                "finish",
            ]
        )
        + "\n"
    )
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
    done = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"sweep failed: {script}\n{done.stderr[-3000:]}")


def scores(runs: Path, seeds) -> dict:
    """Every job's scores: DADP's per variant, BC's one."""
    out = {}
    for seed in seeds:
        record = json.loads((runs / subdir("dadp", seed) / "results.json").read_text())
        for variant, res in record["variants"].items():
            out[f"dadp seed{seed} {variant}"] = res["score_mean"]
        record = json.loads((runs / subdir("baselines", seed) / "results.json").read_text())
        out[f"bc seed{seed}"] = record["score_mean"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--dadp-steps", type=int, default=300)
    parser.add_argument("--baseline-steps", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=None, help="keep the last repeat's runs here")
    args = parser.parse_args()
    paths = {"spawner": run_spawner, "sweep": run_sweep}
    work = Path(tempfile.mkdtemp(prefix="bench_sweep_path_"))
    cache = work / "datasets"
    try:
        # warm-up: generates the data file, both apps' first imports (not timed)
        run_spawner(args, 1, work / "warmup", cache)
        times = {(p, j): [] for p in paths for j in args.jobs}
        last = {}
        for repeat in range(args.repeats):
            for jobs in args.jobs:
                order = list(paths) if repeat % 2 == 0 else list(paths)[::-1]
                for path in order:
                    runs = work / f"{path}-jobs{jobs}-{repeat}"
                    t0 = time.perf_counter()
                    paths[path](args, jobs, runs, cache)
                    times[path, jobs].append(time.perf_counter() - t0)
                    print(
                        f"repeat {repeat} JOBS={jobs} {path:<7} {times[path, jobs][-1]:7.1f} s",
                        flush=True,
                    )
                    last[path, jobs] = runs
        n = 2 * len(args.seeds)
        for jobs in args.jobs:
            old, new = (statistics.median(times[p, jobs]) for p in paths)
            same = scores(last["spawner", jobs], args.seeds) == scores(
                last["sweep", jobs], args.seeds
            )
            print(
                f"JOBS={jobs}: {n} jobs, spawner {old:6.1f} s, sweep {new:6.1f} s, "
                f"sweep / spawner x{new / old:.3f}, {(new - old) / n:+.2f} s per job; "
                f"scores equal on both paths: {same}"
            )
        if args.out is not None:
            for (path, jobs), runs in last.items():
                shutil.copytree(runs, args.out / f"{path}-jobs{jobs}", dirs_exist_ok=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
