"""benchmarks/bench_table_paths.py: the spawner's calls rebuilt from a table script's sweeps, and the
comparison of the two paths' scores and tables."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from conftest import module_from_file

ROOT = Path(__file__).resolve().parents[1]


def _module():
    return module_from_file("benchmarks/bench_table_paths.py")


def test_spawner_plan_runs_every_sweep_job_alone_in_the_folder_its_sweep_gives_it(tmp_path):
    bench = _module()
    settings = {"THREADS": "1", "SEEDS": "0 1", "ALGOS": "td3bc cql"}
    env = bench.script_env(settings, tmp_path / "spawner")
    calls, _ = bench.record_calls(ROOT / "sota-check" / "mini.sh", env, tmp_path / "dry")
    plan = bench.spawner_plan(calls, settings)
    kinds = [kind for kind, *_ in plan]
    assert kinds == ["job"] * 6 + ["step"] * 3  # 2 DADP seeds, 2 algorithms x 2 seeds; 3 tables
    runs = tmp_path / "spawner" / "runs"
    want_dirs = [
        runs / "maze2d-umaze" / "seed0",
        runs / "maze2d-umaze" / "seed1",
        runs / "maze2d-umaze" / "td3bc" / "seed0",
        runs / "maze2d-umaze" / "td3bc" / "seed1",
        runs / "maze2d-umaze" / "cql" / "seed0",
        runs / "maze2d-umaze" / "cql" / "seed1",
    ]
    for (_, argv, extra), run_dir in zip(plan, want_dirs):
        assert argv[0] == "python" and "-m" not in argv
        assert f"hydra.run.dir={run_dir}" in argv
        assert not [
            a for a in argv if a.startswith(("hydra.sweep.", "hydra/launcher", "hydra.launcher"))
        ]
        assert argv.count("threads=1") == 1 and extra["OMP_NUM_THREADS"] == "1"
    seeds = [next(a for a in argv if a.startswith("seed=")) for _, argv, _ in plan[:6]]
    assert seeds == ["seed=0", "seed=1"] * 3
    assert "optim.steps=2000" in plan[4][1] and "algo=cql" in plan[4][1]  # mini.sh's CQL budget
    assert [argv[2] for _, argv, _ in plan[6:]] == ["table1", "table3", "curve"]
    assert all(str(runs) in argv for _, argv, _ in plan[6:])


def test_spawner_plan_divides_the_cpus_among_jobs_when_no_threads_are_set(tmp_path):
    bench = _module()
    settings = {"JOBS": "2", "SEEDS": "0", "ALGOS": "bc"}
    env = bench.script_env(settings, tmp_path / "spawner")
    calls, _ = bench.record_calls(ROOT / "sota-check" / "mini.sh", env, tmp_path / "dry")
    threads = str(max(1, (os.cpu_count() or 1) // 2))
    jobs = [
        (argv, extra) for kind, argv, extra in bench.spawner_plan(calls, settings) if kind == "job"
    ]
    assert len(jobs) == 2
    for argv, extra in jobs:
        assert argv[-1] == f"threads={threads}" and extra["OMP_NUM_THREADS"] == threads
        assert not any(k.startswith("TORCHRL_DADP_") for k in extra)  # no job slots


def test_scores_and_compare_name_every_number_that_differs(tmp_path):
    bench = _module()
    for side, mppi in (("spawner", 0.5), ("sweep", 0.25)):
        runs = tmp_path / side
        (runs / "t" / "seed0").mkdir(parents=True)
        (runs / "t" / "seed0" / "results.json").write_text(
            json.dumps(
                {
                    "variants": {"diffuser": {"score_mean": 1.0, "score_se": float("nan")}},
                    "seconds": 3.0 if side == "spawner" else 4.0,
                }
            )
        )
        (runs / "t" / "mppi").mkdir()
        (runs / "t" / "mppi" / "results.json").write_text(json.dumps({"score_mean": mppi}))
    a, b = bench.scores(tmp_path / "spawner"), bench.scores(tmp_path / "sweep")
    assert set(a) == {
        "t/seed0/results.json.variants.diffuser.score_mean",
        "t/seed0/results.json.variants.diffuser.score_se",
        "t/mppi/results.json.score_mean",
    }  # the seconds are not scores
    got = bench.compare(a, b)
    assert got["compared"] == 3 and not got["equal"]
    assert got["differ"] == {"t/mppi/results.json.score_mean": (0.5, 0.25)}  # NaN = NaN
    assert bench.compare(a, a)["equal"]
    one_side = bench.compare(a, {k: v for k, v in a.items() if "mppi" not in k})
    assert one_side["only_spawner"] == ["t/mppi/results.json.score_mean"] and not one_side["equal"]
    assert not bench.compare({}, {})["equal"]  # nothing to compare is no agreement
    assert math.isnan(a["t/seed0/results.json.variants.diffuser.score_se"])


def test_tables_are_compared_with_each_path_s_folder_named_alike(tmp_path):
    bench = _module()
    for side in ("spawner", "sweep"):
        (tmp_path / side / "results").mkdir(parents=True)
        (tmp_path / side / "results" / "t1.md").write_text(
            f"runs: {tmp_path / side}/runs\n| 1.0 |\n"
        )
    (tmp_path / "spawner" / "results" / "t3.md").write_text("| 2.0 |\n")
    (tmp_path / "sweep" / "results" / "t3.md").write_text("| 2.1 |\n")
    (tmp_path / "spawner" / "results" / "curve.md").write_text("x\n")
    assert bench.tables(tmp_path) == {"curve.md": False, "t1.md": True, "t3.md": False}
