"""Sweeps on real launchers, end to end on this machine: the apps' Hydra multiruns on submitit's
local executor (the Slurm path without Slurm) and on the local joblib launcher, collected into a
table by ``sota-check/collect.py``; a failed job named with its log while the rest is tabled; a
preempted submitit job requeued, resuming from its stage checkpoints to the weights and returns of
a run never interrupted."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_kill import _same_weights

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ["preset=smoke", "threads=1", "eval.variants=[diffuser,dadp-f]", "eval.check_plans=2"]


def _env(**extra) -> dict:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    env.pop("PYTEST_CURRENT_TEST", None)
    return {**env, **extra}


def _app(args, cwd, env=None, check=True) -> subprocess.CompletedProcess:
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "dadp" / "dadp.py"), *args],
        cwd=cwd,
        env=env or _env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    if check:
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def _collect(kind: str, runs: Path, out: Path) -> str:
    done = subprocess.run(
        [sys.executable, str(ROOT / "sota-check" / "collect.py"), kind, str(runs), str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert out.read_text() == done.stdout
    return done.stdout


def _pooled(runs: Path, task: str, variant: str) -> str:
    """The cell collect.py must print: the mean over seeds of each seed's score, ± s.e. over seeds."""
    means = [
        json.loads(f.read_text())["variants"][variant]["score_mean"]
        for f in sorted((runs / task).glob("seed*/results.json"))
    ]
    m = sum(means) / len(means)
    se = (sum((x - m) ** 2 for x in means) / (len(means) - 1) / len(means)) ** 0.5
    return f"{m:.1f} ± {se:.1f} ({len(means)} seeds)"


@pytest.mark.slow  # ~50 s: submitit_local jobs also run in the timeout test, collect.py in test_examples
def test_a_2x2_sweep_on_submitit_local_is_collected_into_a_table(tmp_path):
    runs = tmp_path / "runs"
    _app(
        [
            "-m",
            *SMOKE,
            "task=maze2d-umaze,hopper-medium",
            "seed=0,1",
            "hydra/launcher=submitit_local",
            f"hydra.sweep.dir={runs}",
            f"data.cache={tmp_path / 'cache'}",
        ],
        tmp_path,
    )
    jobs = sorted(p.parent.relative_to(runs).as_posix() for p in runs.glob("*/seed*/results.json"))
    assert jobs == [
        "hopper-medium/seed0",
        "hopper-medium/seed1",
        "maze2d-umaze/seed0",
        "maze2d-umaze/seed1",
    ]
    submitted = [p for p in (runs / ".submitit").iterdir() if any(p.glob("*_result.pkl"))]
    assert len(submitted) == 4  # one submitit job per run, each finished
    for job in jobs:
        config = json.loads((runs / job / "results.json").read_text())["config"]
        seed = int(job[-1])
        assert (config["seed"], config["eval"]["seed"]) == (seed, 1000 * seed)
    table = _collect("table3", runs, tmp_path / "table3.md")
    for task in ("maze2d-umaze", "hopper-medium"):
        (row,) = [line for line in table.splitlines() if line.startswith(f"| {task} |")]
        for variant in ("diffuser", "dadp-f"):
            assert _pooled(runs, task, variant) in row, (task, variant, row)
    assert "Jobs without results" not in table


def test_a_local_sweep_goes_on_past_a_failed_job_and_names_it(tmp_path):
    """joblib, two jobs at once: the job that cannot make its checkpoints folder fails, with its
    traceback in its log; the other three finish; the multirun exits non-zero; collect.py tables
    the three and names the fourth with its log and error."""
    runs = tmp_path / "runs"
    (runs / "hopper-medium" / "seed1").mkdir(parents=True)
    (runs / "hopper-medium" / "seed1" / "checkpoints").write_text("a file where a folder goes")
    out = _app(
        [
            "-m",
            *SMOKE,
            "task=maze2d-umaze,hopper-medium",
            "seed=0,1",
            "hydra/launcher=local",
            "hydra.launcher.n_jobs=2",
            f"hydra.sweep.dir={runs}",
            f"data.cache={tmp_path / 'cache'}",
        ],
        tmp_path,
        check=False,
    )
    assert out.returncode != 0
    done = sorted(p.parent.relative_to(runs).as_posix() for p in runs.glob("*/seed*/results.json"))
    assert done == ["hopper-medium/seed0", "maze2d-umaze/seed0", "maze2d-umaze/seed1"]
    log = runs / "hopper-medium" / "seed1" / "dadp.log"
    assert "FileExistsError" in log.read_text()
    table = _collect("table3", runs, tmp_path / "table3.md")
    (row,) = [line for line in table.splitlines() if line.startswith("| hopper-medium |")]
    assert "seeds)" not in row  # seed 0 alone
    assert _pooled(runs, "maze2d-umaze", "dadp-f") in table
    assert f"- hopper-medium/seed1: no results.json; log {log}: FileExistsError" in table


def test_jobs_of_one_run_folder_wait_for_it_and_reuse_its_stages(tmp_path):
    """Fig. 5 / 6's sweeps: evaluations of one training tagged by the swept value, all in one run
    folder; two jobs at once: the second waits for the folder, then reuses the first one's
    stages, each evaluation with its own results and Hydra record."""
    runs = tmp_path / "runs"
    _app(
        [
            "-m",
            *SMOKE,
            "planner.replan_every=4,8",
            "eval.tag=k_${planner.replan_every}",
            "hydra/launcher=local",
            "hydra.launcher.n_jobs=2",
            f"hydra.sweep.dir={runs}",
            f"data.cache={tmp_path / 'cache'}",
        ],
        tmp_path,
    )
    job = runs / "maze2d-umaze" / "seed0"
    for tag, k in (("k_4", 4), ("k_8", 8)):
        assert (
            json.loads((job / f"results_{tag}.json").read_text())["config"]["planner"][
                "replan_every"
            ]
            == k
        )
        assert (job / ".hydra" / tag / "config.yaml").exists()
    log = (job / "dadp.log").read_text()
    assert "another run holds it" in log
    assert log.count("forward VAE: training") == 1 and log.count("diffusion model: training") == 1
    assert "Jobs without results" not in _collect("sweep", runs, tmp_path / "sweep.md")


@pytest.mark.slow  # ~50 s: a SIGUSR2 requeue and resume also runs in the timeout test
def test_a_preempted_submitit_job_is_requeued_and_resumes_from_its_checkpoints(tmp_path):
    """SIGUSR2 in the middle of the diffusion stage (the signal Slurm sends before a job's time
    limit or a preemption): submitit requeues the job, which resumes in its run folder from the
    stage checkpoints (finished stages not redone) and ends with the weights and returns of a run
    never interrupted."""
    common = [
        *SMOKE,
        "return_model.enabled=true",
        "diffusion.steps=8",
        "checkpoint_interval=2",
        f"data.cache={tmp_path / 'cache'}",
    ]
    straight = tmp_path / "straight"
    _app([*common, f"hydra.run.dir={straight}"], tmp_path)
    runs, marker = tmp_path / "runs", tmp_path / "preempted"
    env = _env(
        PYTHONPATH=os.pathsep.join(
            [str(ROOT / "test" / "preempt"), os.environ.get("PYTHONPATH", "")]
        ),
        KILL_AT="preempt:diffusion:5",
        KILL_AT_ONCE=str(marker),
    )
    _app(
        ["-m", *common, "seed=0", "hydra/launcher=submitit_local", f"hydra.sweep.dir={runs}"],
        tmp_path,
        env=env,
    )
    assert marker.exists()  # the job was signalled once, mid-stage
    job = runs / "maze2d-umaze" / "seed0"
    logs = "".join(p.read_text() for p in (runs / ".submitit").glob("*/*_log.*"))
    assert "Requeued job" in logs, logs[-3000:]
    stages = (job / "dadp.log").read_text()
    assert "this job is preempted" in stages and "diffusion model: resuming" in stages
    assert stages.count("forward VAE: training") == 1  # finished stages are not redone
    assert "forward VAE: checkpoints/forward.pt exists, skipped" in stages
    for name in ("forward.pt", "inverse.pt", "return.pt", "diffusion.pt"):
        _same_weights(straight / "checkpoints" / name, job / "checkpoints" / name)
    returns = [
        {
            v: s["return_mean"]
            for v, s in json.loads((d / "results.json").read_text())["variants"].items()
        }
        for d in (straight, job)
    ]
    assert returns[0] == returns[1]


def test_submitit_local_fits_a_table_job_and_a_job_past_its_limit_resumes(tmp_path):
    """The apps' submitit_local: the plugin's launcher with a time limit of 240 min (the tables'
    longest CPU job is ~110 min; the plugin's is 60). A job still running near its limit (here
    stalled in the diffusion stage past a 1-minute limit) gets the launcher's own SIGUSR2, is
    requeued and resumes from its stage checkpoints to its results."""
    preview = _app(
        ["hydra/launcher=submitit_local", "--cfg", "hydra", "-p", "hydra.launcher"], tmp_path
    )
    assert "timeout_min: 240" in preview.stdout and "LocalLauncher" in preview.stdout
    runs, marker = tmp_path / "runs", tmp_path / "stalled"
    env = _env(
        PYTHONPATH=os.pathsep.join(
            [str(ROOT / "test" / "preempt"), os.environ.get("PYTHONPATH", "")]
        ),
        KILL_AT="stall:diffusion:5",
        KILL_AT_ONCE=str(marker),
    )
    common = [*SMOKE, "diffusion.steps=8", "checkpoint_interval=2", f"data.cache={tmp_path / 'c'}"]
    limit = ["hydra.launcher.timeout_min=1"]  # SIGUSR2 at 30 s (submitit's local delay)
    _app(
        [
            "-m",
            *common,
            "seed=0",
            "hydra/launcher=submitit_local",
            *limit,
            f"hydra.sweep.dir={runs}",
        ],
        tmp_path,
        env=env,
    )
    assert marker.exists()  # the job stalled once, mid-stage
    job = runs / "maze2d-umaze" / "seed0"
    logs = "".join(p.read_text() for p in (runs / ".submitit").glob("*/*_log.*"))
    assert "Requeued job" in logs, logs[-3000:]
    stages = (job / "dadp.log").read_text()
    assert "resuming from the trainer state in" in stages, stages[-3000:]
    assert (job / "results.json").exists()


def test_a_cluster_jobs_threads_are_the_cpus_it_was_allotted(tmp_path, monkeypatch):
    """``threads: null`` (the apps' default): Slurm's SLURM_CPUS_PER_TASK, else the launcher's
    cpus_per_task, else 2; an explicit ``threads=`` wins. The app as a Slurm job of one CPU runs
    torch at one thread."""
    from torchrl_dadp.runtime import DEFAULT_THREADS, job_threads, usable_cpus

    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "8")
    assert job_threads(None) == 8 and job_threads(None, {"cpus_per_task": 3}) == 8
    assert job_threads(4) == 4
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "eight")
    with pytest.raises(ValueError, match="SLURM_CPUS_PER_TASK='eight': expected an integer"):
        job_threads(None)
    monkeypatch.delenv("SLURM_CPUS_PER_TASK")
    assert job_threads(None, {"cpus_per_task": 3}) == 3
    assert (
        job_threads(None, {"n_jobs": 2}) == job_threads(None) == min(DEFAULT_THREADS, usable_cpus())
    )
    run = tmp_path / "run"
    args = ["preset=smoke", "eval.variants=[diffuser]", f"data.cache={tmp_path / 'c'}"]
    _app([*args, f"hydra.run.dir={run}"], tmp_path, env=_env(SLURM_CPUS_PER_TASK="1"))
    machine = json.loads((run / "results.json").read_text())["machine"]
    assert machine["threads_at_start"] == 1 and machine["threads"] == 1


def test_the_slurm_preview_command_of_slurm_yaml_works():
    """slurm.yaml's documented preview (Hydra's --cfg, without -m) prints what a job would ask for."""
    text = (ROOT / "examples" / "hydra" / "launcher" / "slurm.yaml").read_text()
    line = next(x for x in text.splitlines() if "--cfg hydra" in x)
    command = line.lstrip("# ").split()
    assert command[:2] == ["python", "examples/dadp/dadp.py"] and "-m" not in command
    out = subprocess.run(
        [sys.executable, *command[1:]], cwd=ROOT, env=_env(), capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr[-2000:]
    for entry in ("partition: gpu", "cpus_per_task: 8", "timeout_min: 1440", "setup: null"):
        assert entry in out.stdout, out.stdout


def _log_time(line: str) -> float:
    """The time of a Hydra log line (``[2026-12-21 20:13:41,156][dadp][INFO] - ...``)."""
    from datetime import datetime

    stamp = line[1 : line.index("]")]
    return datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()


SCRIPT_SMOKE = [a for a in SMOKE if not a.startswith(("preset=", "threads="))]  # common.sh's


def _table_script(path: Path, *lines: str) -> Path:
    """A sota-check script at ``path``: the smoke preset, seeds 0 and 1, ``JOBS=2`` (its sweeps on
    the machine's two job slots), 5000-step data, then ``lines``."""
    header = ["PRESET=smoke", 'SEEDS="0 1"', "JOBS=2", "DATA_STEPS=5000"]
    path.write_text(
        "\n".join([*header, f"source {ROOT / 'sota-check' / 'common.sh'}", *lines]) + "\n"
    )
    return path


@pytest.mark.slow  # ~50 s: JobSlots' order and limit also in test_runtime's job-slot test
def test_sweeps_of_two_apps_share_the_machines_job_slots(tmp_path):
    """sota-check's local launcher with JOBS=2: a DADP sweep and a baseline sweep (two jobs each)
    start at once in the background and their jobs share the machine's two job slots, in one
    queue: the DADP jobs first (the script's first sweep), never more than two jobs at a time;
    the sweeps' output in their logs; collect.py's timeline of the jobs once both ended."""
    runs, cache = tmp_path / "runs", tmp_path / "cache"
    script = _table_script(
        tmp_path / "two_sweeps.sh",
        f"dadp_sweep task=maze2d-umaze {' '.join(SCRIPT_SMOKE)} data.cache={cache}",
        "baseline_sweep task=maze2d-umaze algo=bc optim.steps=20 optim.batch_size=32 "
        f"network.layers=1 eval.episodes=2 env.max_episode_steps=30 data.cache={cache}",
        f'collect timeline "{tmp_path / "timeline.md"}"',
        "finish",
    )
    out = subprocess.run(
        ["bash", str(script)],
        env=_env(RUNS=str(runs), RESULTS=str(tmp_path / "results")),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "sweep 0: examples/dadp/dadp.py in 2 processes, 2 at a time" in out.stderr
    assert "sweep 1: examples/baselines/offline.py in 2 processes, 2 at a time" in out.stderr
    spans = {}
    for job, log in [
        ("dadp0", "maze2d-umaze/seed0/dadp.log"),
        ("dadp1", "maze2d-umaze/seed1/dadp.log"),
        ("bc0", "maze2d-umaze/bc/seed0/offline.log"),
        ("bc1", "maze2d-umaze/bc/seed1/offline.log"),
    ]:
        lines = (runs / log).read_text().splitlines()
        (held,) = [line for line in lines if "job slot" in line and "of 2" in line]
        end = (runs / log).parent / "results.json"
        spans[job] = (_log_time(held), end.stat().st_mtime)
        config = (runs / log).parent / ".hydra" / "config.yaml"
        assert f"seed: {job[-1]}\n" in config.read_text()
    assert max(spans["dadp0"][0], spans["dadp1"][0]) < min(spans["bc0"][0], spans["bc1"][0])
    for t in {t for span in spans.values() for t in span}:
        assert sum(start <= t < end for start, end in spans.values()) <= 2, spans
    for name in ("sweep0-dadp.log", "sweep1-offline.log"):
        assert (runs / "logs" / name).exists()
    timeline = (tmp_path / "timeline.md").read_text()  # collected once both sweeps ended
    assert (tmp_path / "timeline.png").stat().st_size > 0
    assert "Jobs without results" not in timeline
    rows = [line for line in timeline.splitlines() if line.startswith("| maze2d-umaze")]
    assert [row.split(" | ")[0][2:] for row in rows] == [  # by the time each got its slot
        *sorted(["maze2d-umaze/seed0", "maze2d-umaze/seed1"], key=lambda j: spans[f"dadp{j[-1]}"]),
        *sorted(
            ["maze2d-umaze/bc/seed0", "maze2d-umaze/bc/seed1"], key=lambda j: spans[f"bc{j[-1]}"]
        ),
    ]
    assert "4 jobs (4 with results), wall clock" in timeline


def _processes_in(folder: Path) -> list[int]:
    """The processes whose working directory is in ``folder`` (a sweep's jobs chdir into theirs)."""
    out = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and Path(os.readlink(proc / "cwd")).is_relative_to(folder):
                out.append(int(proc.name))
        except OSError:
            continue
    return out


def test_a_table_script_that_stops_takes_its_background_sweeps_with_it(tmp_path):
    """A script whose step fails while its sweeps run in the background (JOBS=2) ends them, each
    with its joblib workers (a worker outlives its launcher killed alone and would go on
    training): once the script has exited no process is left in the run folders."""
    runs = tmp_path / "runs"
    script = _table_script(
        tmp_path / "fails.sh",
        f"dadp_sweep task=maze2d-umaze {' '.join(SCRIPT_SMOKE)} diffusion.steps=100000 "
        f"data.cache={tmp_path / 'cache'}",
        "false  # a failing step: set -e ends the script",
    )
    out = subprocess.run(
        ["bash", str(script)], env=_env(RUNS=str(runs)), capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 1
    # the jobs had queued (dadp_sweep returns then): both were running in their folders
    assert len((runs / ".slots" / "registered").read_text().splitlines()) == 2
    import time

    deadline = time.monotonic() + 30
    while _processes_in(runs):
        assert time.monotonic() < deadline, f"left running: {_processes_in(runs)}"
        time.sleep(0.2)
    assert not list(runs.glob("*/seed*/results.json"))
