"""The sota-check scripts, dry: a ``python`` on PATH records the app calls instead of running them; every
call must compose into a valid config of its app, and every baseline must be evaluated on the data and
the episodes of the DADP run it sits beside."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import example_config, example_utils, module_from_file
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
# the dry runs' recorder and sweep expansion: the ones the two-paths benchmark rebuilds the
# spawner's calls from
BENCH = module_from_file("benchmarks/bench_table_paths.py")
APPS = {
    "examples/dadp/dadp.py": "dadp",
    "examples/baselines/offline.py": "baselines",
    "examples/sac/sac.py": "sac",
}
# what makes "the same data and episodes" (the composed configs, not the command lines)
SHARED = ("env.name", "env.max_episode_steps", "data.level", "data.steps", "data.seed", "seed")
SHARED_EVAL = ("eval.seed", "eval.episodes")


class Call(list):
    """One recorded command line, with the ``SAC_RUN_*`` and ``TORCHRL_DADP_*`` variables it ran
    with (``.env``)."""

    env: dict


def _call(record: dict) -> Call:
    call = Call(record["args"])
    call.env = record["env"]
    return call


def dry_run(script: str, tmp_path: Path, *args: str, **env) -> tuple[list[Call], str]:
    """The app calls ``sota-check/<script> args...`` makes, in order (nothing is trained), and its
    stderr."""
    run_env = {
        **os.environ,
        "RUNS": str(tmp_path / "runs"),
        "RESULTS": str(tmp_path / "results"),
        **env,
    }
    # timeout: a hang guard (table2.sh starts ~80 Pythons, minutes on a loaded machine)
    calls, stderr = BENCH.record_calls(
        ROOT / "sota-check" / script, run_env, tmp_path, *args, timeout=900
    )
    return [_call(record) for record in calls], stderr


def jobs(call: Call) -> list[Call]:
    """The jobs of one app call: a sweep (``-m``) expanded as Hydra's basic sweeper expands it
    (every combination of the comma lists), or the one run."""
    out = []
    for job in BENCH.expand(list(call)):
        one = Call(job)
        one.env = call.env
        out.append(one)
    return out


def compose(call: Call):
    """``(app, composed config)`` of one job, resolved in the environment it ran with."""
    assert "-m" not in call, "a sweep: compose each of jobs(call)"
    app = APPS[call[0]]
    overrides = [a for a in call[1:] if not a.startswith(("hydra.", "hydra/"))]
    saved = dict(os.environ)
    os.environ.update(getattr(call, "env", {}))
    try:
        cfg = example_config(app, overrides)
        if app == "dadp":
            example_utils("dadp").check_config(cfg)
        OmegaConf.resolve(cfg)  # the environment's SAC runs, eval.tag=lambda_${guidance.lam}
    finally:
        os.environ.clear()
        os.environ.update(saved)
    if "eval" in cfg and cfg.eval.get("seed", 0) is None:  # the apps' rule: null is 1000 * seed
        cfg.eval.seed = 1000 * cfg.seed
    return app, cfg


def app_jobs(calls: list[Call], app: str | None = None) -> list:
    """The composed config of every job of ``calls`` (of ``app``'s, when given), in order."""
    return [
        compose(job)[1]
        for call in calls
        if call[0] in APPS and (app is None or APPS[call[0]] == app)
        for job in jobs(call)
    ]


def select(cfg, key):
    from omegaconf import OmegaConf

    return OmegaConf.select(cfg, key)


SCRIPTS = {
    "table2.sh": {},
    "table2_mini.sh": {},
    "table3.sh": {"PRESET": "cpu"},
    "table3_mini.sh": {},
    "mini.sh": {},
    "table1.sh": {},
    "fig5.sh": {},
    "fig6.sh": {},
}


@pytest.mark.parametrize(
    "script",
    # table2.sh (~70 s) the slowest: its sweeps are also dry-run in the launcher test below, and
    # the pairing this test checks is the same code path for every script
    [pytest.param(s, marks=pytest.mark.slow) if s == "table2.sh" else s for s in SCRIPTS],
)
def test_sota_scripts_compose_and_pair_baselines_with_dadp(script, tmp_path):
    # medium-replay tasks need a SAC run folder: a recorded one, so no SAC re-run is planned
    sac = {f"SAC_RUN_{e}": str(tmp_path / e) for e in ("Hopper", "Walker2d", "HalfCheetah")}
    calls, _ = dry_run(script, tmp_path, SEEDS="1", **SCRIPTS[script], **sac)
    composed = [compose(job) for c in calls if c[0] in APPS for job in jobs(c)]
    dadp = {}
    for app, cfg in composed:
        if app == "dadp":
            dadp.setdefault((cfg.env.name, cfg.data.level, cfg.seed), cfg)
    assert dadp, f"{script} runs no DADP"
    for (_, level, _), cfg in dadp.items():
        if level == "medium-expert" and script == "table2.sh":
            # the generator's --steps is per half (medium, then expert): D4RL's 2M in all
            assert cfg.data.steps == 1_000_000, script
    for app, cfg in composed:
        if app != "baselines":
            continue
        key = (cfg.env.name, cfg.data.level, cfg.seed)
        assert key in dadp, f"{script}: baseline {cfg.algo.name} on {key} has no DADP run beside it"
        for k in SHARED + SHARED_EVAL:
            assert select(cfg, k) == select(dadp[key], k), (script, cfg.algo.name, key, k)


def test_locomotion_minis_run_the_protocol_of_docs_locomotion(tmp_path):
    """table3_mini.sh: hopper-medium at 1M steps, training seeds 0 and 1 (SEEDS="0 1 2": the reported
    table), evaluation seed 1000·s, full-length episodes, 3-step DDIM replanning every step; the
    baselines on the same data and episodes; JOBS=2: every sweep started at once, each job in a
    process of its own, queued for the machine's two job slots in the script's order;
    table2_mini.sh skips envs without SAC actors."""
    calls, stderr = dry_run("table3_mini.sh", tmp_path)
    sweeps = [c for c in calls if c[0] in APPS]
    assert all("-m" in c and f"hydra.launcher.n_jobs={len(jobs(c))}" in c for c in sweeps)
    assert [len(jobs(c)) for c in sweeps] == [2, 4, 2]
    assert [c.env["TORCHRL_DADP_JOB_PRIORITY"] for c in sweeps] == ["0", "1", "2"]
    slots = {c.env["TORCHRL_DADP_JOB_SLOTS"] for c in sweeps}
    assert slots == {f"{tmp_path / 'runs' / '.slots'}:2"}
    assert all(f"hydra.sweep.dir={tmp_path / 'runs'}" in c for c in sweeps)
    runs = app_jobs(calls, "dadp")
    assert [(c.seed, c.eval.seed) for c in runs] == [(0, 0), (1, 1000)]
    for c in runs:
        assert (c.env.name, c.data.level, c.data.steps) == ("Hopper-v5", "medium", 1_000_000)
        assert c.env.max_episode_steps is None  # Hopper-v5's own 1000-step limit
        assert (c.planner.sampler, c.planner.num_sample_steps, c.planner.replan_every) == (
            "ddim",
            3,
            1,
        )
        assert (c.diffusion.steps, c.eval.episodes, c.eval.variants) == (
            8000,
            10,
            ["diffuser", "dadp-f", "dadp-i"],
        )
    baselines = app_jobs(calls, "baselines")
    assert sorted((c.algo.name, c.seed) for c in baselines) == [
        (algo, seed) for algo in ("bc", "iql", "td3bc") for seed in (0, 1)
    ]
    # the reported table: three seeds, JOBS=1: one job after the other, at the apps' own threads
    calls, stderr = dry_run(
        "table3_mini.sh", tmp_path, SEEDS="0 1 2", JOBS="1", RUNS=str(tmp_path / "runs1")
    )
    assert all("hydra.launcher.n_jobs=1" in c for c in calls if c[0] in APPS)
    # no job slots: one sweep after the other
    assert not any(k.startswith("TORCHRL_DADP_") for c in calls if c[0] in APPS for k in c.env)
    in_order = app_jobs(calls)
    # planners, then IQL / TD3+BC (each seed's two), then BC
    assert [c.seed for c in in_order] == [0, 1, 2, 0, 0, 1, 1, 2, 2, 0, 1, 2]
    assert {c.threads for c in in_order} == {None}  # the apps' default: 2 outside a cluster job
    assert [c[1] for c in calls if c[0] == "sota-check/collect.py"] == ["table3", "table2", "seeds"]
    # ALGOS="": the planners only
    calls, _ = dry_run("table3_mini.sh", tmp_path, ALGOS="", RUNS=str(tmp_path / "runs3"))
    assert [c[0] for c in calls if c[0] in APPS] == ["examples/dadp/dadp.py"]

    table2_calls, stderr = dry_run("table2_mini.sh", tmp_path, RUNS=str(tmp_path / "runs2"))
    shipped = {p.name for p in (ROOT / "torchrl_dadp" / "assets" / "sac").iterdir()}
    planners = app_jobs(table2_calls, "dadp")
    assert {c.env.name for c in planners} == shipped & {
        "Hopper-v5",
        "Walker2d-v5",
        "HalfCheetah-v5",
    }
    assert {c.data.level for c in planners} == {"medium"}  # LEVELS' default
    assert {(c.diffusion.steps, c.eval.episodes, c.data.steps) for c in planners} == {
        (4000, 10, 200_000)
    }
    both, _ = dry_run(
        "table2_mini.sh", tmp_path, LEVELS="medium medium-expert", RUNS=str(tmp_path / "runs4")
    )
    assert {c.data.level for c in app_jobs(both, "dadp")} == {"medium", "medium-expert"}
    if "Walker2d-v5" not in shipped:
        assert "skipping walker2d: no SAC actors ship for Walker2d-v5" in stderr
    assert "skipping hopper-medium-replay: set SAC_RUN_Hopper" in stderr


def test_every_table_script_sweeps_on_the_chosen_launcher(tmp_path):
    """Every training of the table scripts is a job of an app's sweep (``-m``) into RUNS on
    LAUNCHER (slurm: the partition); nothing runs outside a sweep."""
    for script in ("table1.sh", "table2.sh", "table3.sh", "mini.sh", "fig5.sh", "fig6.sh"):
        calls, _ = dry_run(
            script,
            tmp_path,
            SEEDS="0 1",
            PRESET="cpu",
            LAUNCHER="slurm",
            PARTITION="gpu",
            RUNS=str(tmp_path / script),
            **{f"SAC_RUN_{e}": str(tmp_path / e) for e in ("Hopper", "Walker2d", "HalfCheetah")},
        )
        apps = [
            c for c in calls if c[0] in ("examples/dadp/dadp.py", "examples/baselines/offline.py")
        ]
        assert apps, script
        for c in apps:
            assert c[1] == "-m", (script, c)
            assert "hydra/launcher=slurm" in c and "hydra.launcher.partition=gpu" in c, script
            assert any(a.startswith("hydra.sweep.dir=") for a in c), script
    # fig5: one training per task, its evaluations tagged by the swept value
    calls, _ = dry_run(
        "fig5.sh",
        tmp_path,
        PRESET="cpu",
        ENVS="hopper",
        RUNS=str(tmp_path / "f5"),
        SAC_RUN_Hopper=str(tmp_path / "Hopper"),
    )
    tags = [(c.env.name, c.data.level, c.eval.tag, c.seed) for c in app_jobs(calls, "dadp")]
    assert ("Hopper-v5", "medium", "lambda_0.5", 0) in tags
    assert ("Hopper-v5", "medium-replay", "beta_0.01", 0) in tags and len(tags) == 9


def test_collect_seeds_pairs_each_seed_and_pools_the_differences(tmp_path):
    runs = tmp_path / "runs"
    # per-episode scores: dadp-f gains (1, 3) on seed 0 and (3, 5) on seed 1; dadp-i (+1, -1), (+2, -2)
    episodes = {
        0: ([30.0, 30.0], [31.0, 33.0], [31.0, 29.0]),
        1: ([30.0, 30.0], [33.0, 35.0], [32.0, 28.0]),
    }
    for seed, delta in ((0, 2.0), (1, 4.0)):
        folder = runs / "hopper-medium" / f"seed{seed}"
        folder.mkdir(parents=True)
        base = {"score_mean": 30.0, "score_se": 1.0, "episodes": 10, "episode_length_mean": 310.4}
        base_scores, f_scores, i_scores = episodes[seed]
        aligned = {
            **base,
            "score_mean": 30.0 + delta,
            "scores": f_scores,
            "paired_vs_diffuser": {"mean": delta, "se": 0.5},
            "plan_check": {"sim_e_normalized": 1.25, "vae_e_forward": 1.5, "vae_e_inverse": 7.0},
        }
        inverse = {**base, "scores": i_scores, "paired_vs_diffuser": {"mean": 0.0, "se": 1.0}}
        record = {
            "variants": {
                "diffuser": {**base, "scores": base_scores},
                "dadp-f": aligned,
                "dadp-i": inverse,
            },
            "machine": {  # runtime.machine_record()'s fields: the two seeds on two hosts
                "cpu": "AMD EPYC",
                "cpu_flags": ["avx2", "fma"] + ["avx512f"] * seed,
                "cpu_capability": ["AVX2", "AVX512"][seed],
                "packages": {"torch": "2.13.0+cpu", "mujoco": "4.2.0"},
            },
        }
        (folder / "results.json").write_text(json.dumps(record))
    (runs / "hopper-medium" / "iql" / "seed0").mkdir(parents=True)  # baselines are not seeds
    out = tmp_path / "seeds.md"
    subprocess.run(
        [sys.executable, str(ROOT / "sota-check" / "collect.py"), "seeds", str(runs), str(out)],
        check=True,
        capture_output=True,
    )
    text = out.read_text()
    assert "| hopper-medium | 0 | diffuser | 30.0 ± 1.0 (10) | 310 | – | – | – | – |" in text
    assert text.rstrip().endswith(
        "Ran on: AMD EPYC (avx2, fma; ATen AVX2), torch 2.13.0+cpu, mujoco 4.2.0: 1 result file; "
        "AMD EPYC (avx2, fma, avx512f; ATen AVX512), torch 2.13.0+cpu, mujoco 4.2.0: 1 result file."
    )
    assert (
        "| hopper-medium | 1 | dadp-f | 34.0 ± 1.0 (10) | 310 | +4.0 ± 0.5 | 1.25 | 1.5 | 7 |"
        in text
    )
    # dadp-f: differences 1, 3, 3, 5 (s.e. sqrt(8/3/4) = 0.8) and 3.0 ± 1.0 over seeds: both beyond 2 s.e.;
    # dadp-i: 1, -1, 2, -2 (s.e. sqrt(10/3/4) = 0.9)
    assert (
        "| hopper-medium | dadp-f | 3.0 ± 1.0 (2 seeds) | +3.0 ± 0.8 (4) | 4 / 0 | better | 2 |"
        in text
    )
    assert (
        "| hopper-medium | dadp-i | 0.0 ± 0.0 (2 seeds) | +0.0 ± 0.9 (4) | 2 / 2 | no difference | 2 |"
        in text
    )


def test_alignment_seeds_trains_seeds_1_2_and_measures_every_seed(tmp_path):
    """alignment_seeds.sh: seed 0 is the shipped bundle, seeds 1 and 2 the main job's recipe at one
    thread; every seed's model is measured on its own reported episodes (eval.seed=1000*s, 50) as
    the pre-registered rows, and the three results are pooled."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from alignment_options import ROWS
    finally:
        sys.path.pop(0)
    calls, _ = dry_run("alignment_seeds.sh", tmp_path)
    trains = [c for c in calls if c[0] == "examples/dadp/dadp.py"]
    measures = [c for c in calls if c[0] == "benchmarks/alignment_options.py"]
    assert [select(compose(c)[1], "seed") for c in trains] == [1, 2]
    for c in trains:
        cfg = compose(c)[1]
        assert select(cfg, "threads") == 1 and select(cfg, "diffusion.steps") == 8000
    pool_inverse, pool = measures.pop(), measures.pop()
    assert pool[1] == "--pool" and len(pool) == 5
    assert pool_inverse[:5] == pool and pool_inverse[5:] == [
        "--reference",
        "diffuser/inverse-nearest",
    ]
    for seed, call in zip((0, 1, 2), measures):
        value = dict(zip(call[1::2], call[2::2]))
        assert value["--seed"] == str(1000 * seed) and value["--episodes"] == "50"
        assert value["--source"] == (
            "pretrained:maze2d-umaze" if seed == 0 else trains[seed - 1][-1].split("=", 1)[1]
        )
        rows = call[call.index("--rows") + 1 : call.index("--out")]
        assert rows and all(r in ROWS for r in rows) and rows[0] == "diffuser"


def test_alignment_hopper_trains_the_pretrained_recipe_and_measures_every_row(tmp_path):
    """alignment_hopper.sh: seeds without checkpoints train pretrained:hopper-medium's recipe (seed
    0 in SEED0, the others in RUNS); every row of every seed is one DDPM-20 closed-loop measurement
    on 10 episodes of eval.seed=1000*s with one candidate, in its own file, and all are pooled
    against the unaligned row."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from alignment_options import HOPPER_ROWS
    finally:
        sys.path.pop(0)
    seed0 = tmp_path / "seed0"
    calls, _ = dry_run("alignment_hopper.sh", tmp_path, SEED0=str(seed0))
    trains = [compose(c)[1] for c in calls if c[0] == "examples/dadp/dadp.py"]
    measures = [c for c in calls if c[0] == "benchmarks/alignment_options.py"]
    pretrained, _ = dry_run("pretrained.sh", tmp_path, "hopper-medium", RUNS=str(tmp_path / "p"))
    (recipe,) = [compose(c)[1] for c in pretrained if c[0] == "examples/dadp/dadp.py"]
    assert [select(c, "seed") for c in trains] == [0, 1, 2]
    for cfg in trains:
        for key in ("data.steps", "diffusion.steps", "return_model.steps", "dynamics.steps"):
            assert select(cfg, key) == select(recipe, key), key
        assert select(cfg, "threads") == 1 and select(cfg, "eval.seed") == 1000 * select(
            cfg, "seed"
        )
    pool = measures.pop()
    assert pool[1] == "--pool" and pool[-2:] == ["--reference", "loco/diffuser"]
    assert len(measures) == 9 and pool[2:-2] == [m[m.index("--out") + 1] for m in measures]
    for i, call in enumerate(measures):
        seed = i // 3
        value = dict(zip(call[1::2], call[2::2]))
        assert value["--source"] == (
            str(seed0) if seed == 0 else f"{tmp_path}/runs/hopper-medium/seed{seed}"
        )
        assert value["--seed"] == str(1000 * seed) and value["--episodes"] == "10"
        sample = call[call.index("--sample") + 1 : call.index("--out")]
        assert sample == ["sampler=ddpm", "num_sample_steps=null", "num_candidates=1"]
        assert value["--rows"] in HOPPER_ROWS
    assert [m[m.index("--rows") + 1] for m in measures[:3]] == [
        "loco/diffuser",
        "loco/paper",
        "loco/final-only-n10-b10",
    ]


def test_pretrained_recipes_are_the_runs_of_their_tables(tmp_path):
    """pretrained.sh trains exactly table3_mini.sh's seed 0 (hopper-medium), the README main job
    at one thread (maze2d-umaze) and the main job itself at 32000 updates (maze2d-umaze-32k, the
    compute curve's pick), the U-Maze ones validated on eval.seed=100 and reported on the main
    job's episodes, then exports and evaluates the bundle with its card's entries."""
    calls, _ = dry_run("table3_mini.sh", tmp_path, SEEDS="0", ALGOS="", JOBS="1")
    (table3_seed0,) = app_jobs(calls, "dadp")
    app = "examples/dadp/dadp.py"

    def umaze_runs(*umaze):
        return [
            compose(
                Call([app, *umaze, "eval.seed=100", "eval.episodes=20", "eval.tag=validation"])
            )[1],
            compose(Call([app, *umaze]))[1],  # the main job's 50 episodes
        ]

    every = ["eval.every=8000", "eval.every_episodes=20"]
    pre = tmp_path / "pre"
    recipes = {
        "hopper-medium": ([table3_seed0], pre / "hopper-medium"),
        "maze2d-umaze": (
            umaze_runs("diffusion.steps=8000", *every, "threads=1"),
            pre / "maze2d-umaze",
        ),
        "maze2d-umaze-32k": (
            umaze_runs("diffusion.steps=32000", *every),
            pre / "maze2d-umaze-32k" / "maze2d-umaze",
        ),
    }
    for name, (reference, folder) in recipes.items():
        calls, _ = dry_run("pretrained.sh", tmp_path, name, RUNS=str(pre))
        train = app_jobs(calls, "dadp")
        assert train == reference, name
        runs = [c for c in calls if c[0] == app]
        assert all(f"hydra.run.dir={folder / 'seed0'}" in c for c in runs), name  # the exported one
        export, evaluate = [c for c in calls if c[0] == "-m"]
        assert export[2:4] == ["export", str(folder / "seed0")]
        card = export[export.index("--card") + 1]
        assert json.loads((ROOT / card).read_text())["name"] == name
        assert ("--int8" in export) == (name == "hopper-medium")
        assert evaluate[2:4] == ["evaluate", export[4]]
        threads = evaluate[evaluate.index("--threads") + 1]  # the training run's
        assert threads == str(select(train[0], "threads") or 2), name  # null: the app's 2
    out = subprocess.run(
        ["bash", str(ROOT / "sota-check" / "pretrained.sh"), "walker2d-medium"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "no pretrained recipe named walker2d-medium" in out.stderr


def test_sac_run_replays_a_resumed_run_in_its_segments(tmp_path):
    """common.sh's sac_run re-runs the shipped SAC run to its medium frames; a run that was resumed
    (selection.json's medium_replay.resumed_at) is re-run in the same segments, the first from
    scratch and each later one resuming, so its buffer is the shipped one."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    calls = tmp_path / "calls"
    stub = bin_dir / "python"  # medium_replay of a selection resumed at 100k and 230k; SAC recorded
    stub.write_text(
        "#!/usr/bin/env bash\n"
        f'if [ "$1" = -c ]; then echo "100000 230000 340000"; exit 0; fi\n'
        f'echo "$*" >> {calls}\n'
    )
    stub.chmod(0o755)
    script = f"source {ROOT / 'sota-check' / 'common.sh'}; sac_run Walker2d-v5"
    out = subprocess.run(
        ["bash", "-c", script],
        env={
            **os.environ,
            "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
            "RUNS": str(tmp_path),
        },
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"{tmp_path}/sac/Walker2d-v5"
    run = f"hydra.run.dir={tmp_path}/sac/Walker2d-v5"
    assert calls.read_text().splitlines() == [
        f"examples/sac/sac.py env.name=Walker2d-v5 collector.total_frames={frames} "
        f"checkpoint.resume={resume} {run}"
        for frames, resume in ((100000, "false"), (230000, "true"), (340000, "true"))
    ]


def test_walker2d_medium_replay_re_runs_the_shipped_sac_run_in_its_segments(tmp_path):
    """Without SAC_RUN_Walker2d, walker2d-medium-replay is trained on the shipped Walker2d run re-run
    by sac_run: from scratch to its resume point, then resumed to the medium frames (selection.json)."""
    selection = json.loads(
        (ROOT / "torchrl_dadp/assets/sac/Walker2d-v5/selection.json").read_text()
    )
    replay = selection["medium_replay"]
    calls, _ = dry_run(
        "table3.sh", tmp_path, PRESET="cpu", SEEDS="0", TASKS="walker2d-medium-replay"
    )
    sac = [c for c in calls if c[0] == "examples/sac/sac.py"]
    run = str(tmp_path / "runs" / "sac" / "Walker2d-v5")
    stops = [*replay["resumed_at"], replay["frames"]]
    assert stops == [100_000, 420_000, 440_000]
    assert [(select(compose(c)[1], "collector.total_frames"), c[3]) for c in sac] == [
        (stop, f"checkpoint.resume={'true' if i else 'false'}") for i, stop in enumerate(stops)
    ]
    assert all(c[-1] == f"hydra.run.dir={run}" for c in sac)
    (dadp,) = app_jobs(calls, "dadp")
    assert (dadp.env.name, dadp.data.level, dadp.data.run) == ("Walker2d-v5", "medium-replay", run)


def test_scaling_trains_one_run_per_horizon_with_geometric_snapshots_and_measures_each(tmp_path):
    """scaling.sh: one sweep of the main job's recipe, H 128 and H 64, to 64k updates with the EMA
    model kept at 2k ... 64k (doubling), each job in RUNS/H<h>/seed<s>; then every run measured on
    the validation seed (100) and the reported seed (0, 50 episodes) and the table built."""
    calls, _ = dry_run("scaling.sh", tmp_path)
    (train,) = [c for c in calls if c[0] == "examples/dadp/dadp.py"]
    measures = [c for c in calls if c[0] == "benchmarks/scaling.py"]
    expanded = [compose(job)[1] for job in jobs(train)]
    assert [select(cfg, "data.horizon") for cfg in expanded] == [128, 64]
    for cfg in expanded:
        assert select(cfg, "diffusion.steps") == 64000 and select(cfg, "diffusion.dim") == 16
        assert list(select(cfg, "diffusion.snapshots")) == [2000 * 2**k for k in range(6)]
        assert select(cfg, "planner.action_mode") == "follow" and select(cfg, "seed") == 0
    assert "hydra.sweep.subdir=H${data.horizon}/seed${seed}" in train
    report = measures.pop()
    assert report[1] == "report" and [Path(p).name for p in report[2:4]] == [
        "H128-seed0.json",
        "H64-seed0.json",
    ]
    for h, call in zip((128, 64), measures):
        value = dict(zip(call[3::2], call[4::2]))
        assert call[1] == "measure" and call[2].endswith(f"runs/H{h}/seed0")
        assert value["--validation-seed"] == "100" and value["--report-seed"] == "0"
        assert value["--episodes"] == "50"
    # the rows it measures are fixed in the script, before any point: every one buildable
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        scaling = module_from_file("benchmarks/scaling.py")
    finally:
        sys.path.pop(0)
    assert list(scaling.ROWS)[:3] == ["diffuser", "dadp-f", "dadp-f-final"]
    # a training option's arm: its overrides in every job, its own folders and files
    calls, _ = dry_run(
        "scaling.sh",
        tmp_path,
        OPTIONS="diffusion.start_relative=true",
        TAG="-relative",
        HORIZONS="128",
        RUNS=str(tmp_path / "runs2"),
    )
    (train,) = [c for c in calls if c[0] == "examples/dadp/dadp.py"]
    (cfg,) = [compose(job)[1] for job in jobs(train)]
    assert select(cfg, "diffusion.start_relative") is True
    assert "hydra.sweep.subdir=H${data.horizon}-relative/seed${seed}" in train
    measure, report = [c for c in calls if c[0] == "benchmarks/scaling.py"]
    assert measure[2].endswith("runs2/H128-relative/seed0")
    assert report[-1].endswith("scaling-relative.md")
