"""Smoke tests of the example scripts with tiny settings (seconds each)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import example_config, example_utils

ROOT = Path(__file__).resolve().parents[1]


def _run(args, cwd, timeout=300):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out.stdout


def test_dataset_summary(tmp_path):
    out = _run(
        [
            str(ROOT / "examples" / "dataset_summary.py"),
            "--steps",
            "600",
            "--horizon",
            "8",
            "--out",
            str(tmp_path),
        ],
        tmp_path,
    )
    assert "file round trip identical to the rollout buffer: True" in out
    assert (tmp_path / "hopper-v5-random.hdf5").exists()


def _sac(run, cwd, frames=1200, every=None):
    _run(
        [
            str(ROOT / "examples" / "sac" / "sac.py"),
            f"collector.total_frames={frames}",
            "collector.init_random_frames=400",
            "collector.frames_per_batch=300",
            f"checkpoint.every_frames={every or frames // 2}",
            "checkpoint.eval_episodes=1",
            f"hydra.run.dir={run}",
        ],
        cwd,
    )


def test_sac_checkpoints_and_replay(tmp_path):
    run = tmp_path / "sac"
    _sac(run, tmp_path)
    index = json.loads((run / "index.json").read_text())
    assert [e["frames"] for e in index] == [600, 1200]
    from torchrl_dadp.data import load_offline_dataset
    from torchrl_dadp.data.generation.locomotion import load_actor_checkpoint

    actor, meta = load_actor_checkpoint(run / index[-1]["path"])
    assert meta["env_name"] == "Hopper-v5" and meta["observation_dim"] == 11
    # the export script: evaluated checkpoints, the chosen actors and their selection record
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "export_actors", ROOT / "examples" / "sac" / "export_actors.py"
    )
    export = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(export)
    shipped = tmp_path / "assets"
    assert (
        export.main(
            [
                "--run",
                str(run),
                "--env",
                "Hopper-v5",
                "--out",
                str(shipped),
                "--episodes",
                "2",
                "--all",
            ]
        )
        == 0
    )
    selection = json.loads((shipped / "selection.json").read_text())
    assert {p.name for p in shipped.iterdir()} == {"medium.pt", "expert.pt", "selection.json"}
    assert all(e["selection_episodes"] == 2 for e in selection["history"])
    assert selection["expert"]["selection_return"] == max(
        e["selection_return"] for e in selection["history"]
    )
    assert selection["medium_replay"]["frames"] == selection["medium"]["frames"]
    replay = load_offline_dataset(run / "replay.hdf5")
    assert replay.metadata["steps"] == 1200
    # the medium-replay generator reads the run folder
    from torchrl_dadp.data.generate import main as generate

    assert (
        generate(
            [
                "locomotion",
                "--level",
                "medium-replay",
                "--run",
                str(run),
                "--out",
                str(tmp_path / "mr.hdf5"),
            ]
        )
        == 0
    )
    assert (
        generate(
            [
                "locomotion",
                "--level",
                "medium",
                "--run",
                str(run),
                "--steps",
                "500",
                "--out",
                str(tmp_path / "m.hdf5"),
            ]
        )
        == 0
    )


@pytest.mark.slow  # two SAC runs (~40 s); the resume test below runs SAC in the default suite
def test_sac_run_is_reproducible_and_medium_replay_is_checked(tmp_path, monkeypatch, capsys):
    """Two SAC runs with the same settings write the same buffer and actors, bit for bit (what makes
    medium-replay reproducible from the committed actors' selection); the generator checks a re-run's
    buffer against the digest the shipped selection records."""
    import torch

    import torchrl_dadp.data.generate as generate_module
    from torchrl_dadp.data import read_d4rl_hdf5
    from torchrl_dadp.data.generation.locomotion import export_actors, replay_digest

    a, b = tmp_path / "a", tmp_path / "b"
    _sac(a, tmp_path, frames=800)
    _sac(b, tmp_path, frames=800)
    ra, rb = read_d4rl_hdf5(a / "replay.hdf5"), read_d4rl_hdf5(b / "replay.hdf5")
    for key in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts"):
        assert (ra[key] == rb[key]).all(), key
    for name in ("actor_0000600.pt", "actor_0000900.pt"):
        wa = torch.load(a / "checkpoints" / name, weights_only=True)["state_dict"]
        wb = torch.load(b / "checkpoints" / name, weights_only=True)["state_dict"]
        assert all(torch.equal(wa[k], wb[k]) for k in wa)

    shipped = tmp_path / "assets"
    selection = export_actors(a, "Hopper-v5", shipped)
    frames = selection["medium_replay"]["frames"]
    assert selection["medium_replay"]["digest"] == replay_digest(
        {k: v[:frames] for k, v in ra.items() if k != "timeouts"}
        | {"timeouts": _closed(ra, frames)}
    )
    monkeypatch.setattr(generate_module, "sac_assets_dir", lambda env: shipped)
    out = tmp_path / "mr.hdf5"
    args = ["locomotion", "--level", "medium-replay", "--run", str(b), "--out", str(out)]
    assert generate_module.main(args) == 0  # the re-run is recognised: the shipped frames
    assert "reproduces the shipped one" in capsys.readouterr().out
    import h5py

    with h5py.File(out) as f:
        assert bool(f["metadata/reproduces_shipped"][()]) and len(f["actions"]) == frames
        assert f["metadata/replay_digest"][()].decode() == selection["medium_replay"]["digest"]
    # a buffer that differs from the shipped one is named
    (shipped / "selection.json").write_text(
        (shipped / "selection.json")
        .read_text()
        .replace(selection["medium_replay"]["digest"], "0" * 64)
    )
    with pytest.warns(UserWarning, match="differ from the shipped ones"):
        generate_module.main([*args, "--medium-frames", str(frames), "--overwrite"])
    capsys.readouterr()
    assert generate_module.main([*args, "--medium-frames", "5000", "--overwrite"]) == 2
    assert "holds 900 transitions, fewer than the 5,000 asked for" in capsys.readouterr().err


@pytest.mark.slow  # two SAC runs and an export (25–55 s); test_sac_checkpoints_and_replay keeps SAC in the default suite
def test_sac_resumes_from_its_state(tmp_path):
    """The same command in the same folder continues from ``state.pt``: the index goes on, the replay
    keeps every transition (the resumed episodes are new ids), and a finished run does nothing."""
    from torchrl_dadp.data import load_offline_dataset

    run = tmp_path / "sac"
    _sac(run, tmp_path, frames=1200)
    first = json.loads((run / "index.json").read_text())
    _sac(run, tmp_path, frames=1800)
    index = json.loads((run / "index.json").read_text())
    assert index[:2] == first and index[2]["frames"] == 1800 and index[2]["resumed_at"] == 1200
    assert index[2]["wall_s"] > first[-1]["wall_s"]
    replay = load_offline_dataset(run / "replay.hdf5")
    assert replay.metadata["steps"] == 1800
    # the episode cut at the resume point ends there; the resumed run's first episode starts anew
    episode = replay.transitions["episode"]
    assert episode[1199] != episode[1200]
    before = (run / "replay.hdf5").read_bytes()
    _sac(run, tmp_path, frames=1800)  # nothing left to collect
    assert (run / "replay.hdf5").read_bytes() == before
    # the shipped selection says where the run resumed: sota-check's sac_run re-runs it in the
    # same segments, the only way to the same buffer (a resumed run starts new episodes there)
    from torchrl_dadp.data.generation.locomotion import export_actors, medium_target

    index[2]["selection_return"] = medium_target("Hopper-v5")  # the 1800-frame actor is medium
    (run / "index.json").write_text(json.dumps(index))
    selection = export_actors(run, "Hopper-v5", tmp_path / "assets")
    assert selection["medium"]["frames"] == 1800
    assert selection["medium_replay"]["resumed_at"] == [1200]
    assert [e.get("resumed_at") for e in selection["history"]] == [None, None, 1200]


@pytest.mark.slow  # two SAC runs (~40 s alone, 2 min beside two SAC runs)
def test_sac_run_does_not_depend_on_its_total_frames(tmp_path):
    """A run to 1800 frames passes 1200 in the state a run to 1200 ends in: the same checkpoints,
    evaluations and buffer. So a shipped run stopped after a checkpoint and resumed (its medium-replay)
    is re-run by sota-check's sac_run as segments that stop exactly at the resume points."""
    import torch

    from torchrl_dadp.data import load_offline_dataset

    short, long = tmp_path / "short", tmp_path / "long"
    _sac(short, tmp_path, frames=1200, every=600)
    _sac(long, tmp_path, frames=1800, every=600)
    a = json.loads((short / "index.json").read_text())
    b = json.loads((long / "index.json").read_text())
    assert [e["frames"] for e in b] == [600, 1200, 1800]
    for x, y in zip(a, b[:2]):
        assert x["eval_returns"] == y["eval_returns"]
        wa = torch.load(short / x["path"], weights_only=True)
        wb = torch.load(long / y["path"], weights_only=True)
        assert all(torch.equal(v, wb["state_dict"][k]) for k, v in wa["state_dict"].items())
    ra = load_offline_dataset(short / "replay.hdf5").transitions
    rb = load_offline_dataset(long / "replay.hdf5").transitions[:1200]
    for key in ("observation", "action", ("next", "reward"), ("next", "observation")):
        assert torch.equal(ra[key], rb[key]), key


def test_sac_state_round_trip_and_mismatch(tmp_path):
    """``save_state`` / ``load_state`` restore the networks, target networks, temperature and Adam's
    moments exactly; a folder of another env is one clear error."""
    import torch

    utils = example_utils("sac")
    cfg = example_config("sac", ["collector.total_frames=1000"])
    env = utils.make_environment(cfg)

    def build():
        actor, qvalue = utils.make_sac_agent(cfg, env)
        loss, _ = utils.make_loss(cfg, actor, qvalue, env.action_spec)
        return loss, utils.make_optimizer(cfg, loss)

    torch.manual_seed(0)
    loss, optimizer = build()
    buffer = utils.make_replay_buffer(cfg)
    buffer.extend(env.rollout(300, break_when_any_done=False))
    for _ in range(3):
        out = loss(buffer.sample())
        optimizer.zero_grad()
        (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
        optimizer.step()
    history = env.rollout(5)
    path = tmp_path / "state.pt"
    utils.save_state(
        path,
        loss=loss,
        optimizer=optimizer,
        history=history,
        frames=300,
        next_ckpt=600,
        index=[],
        wall_s=1.0,
        env_name=cfg.env.name,
        hidden_sizes=list(cfg.network.hidden_sizes),
    )
    torch.manual_seed(1)
    fresh, fresh_opt = build()
    assert not all(
        torch.equal(a, b) for a, b in zip(fresh.state_dict().values(), loss.state_dict().values())
    )
    state = utils.load_state(path, cfg, fresh, fresh_opt)
    assert state["frames"] == 300 and (state["history"] == history).all()
    for key, value in loss.state_dict().items():
        assert torch.equal(fresh.state_dict()[key], value), key
    moments = [s["exp_avg"] for s in optimizer.state_dict()["state"].values()]
    restored = [s["exp_avg"] for s in fresh_opt.state_dict()["state"].values()]
    assert len(moments) > 0 and all(torch.equal(a, b) for a, b in zip(moments, restored))
    other = example_config("sac", ["env.name=HalfCheetah-v5"])
    with pytest.raises(ValueError, match="holds a Hopper-v5 run .* not HalfCheetah-v5"):
        utils.load_state(path, other, fresh, fresh_opt)


def _closed(arrays, frames):
    timeouts = arrays["timeouts"][:frames].copy()
    timeouts[-1] |= not arrays["terminals"][frames - 1]
    return timeouts


def test_train_dynamics(tmp_path):
    run = tmp_path / "dyn"
    out = _run(
        [
            str(ROOT / "examples" / "dynamics" / "train_dynamics.py"),
            "data.steps=3000",
            "optim.steps=50",
            "dynamics.validation_interval=20",
            "threads=1",
            f"data.cache={tmp_path / 'cache'}",
            f"hydra.run.dir={run}",
        ],
        tmp_path,
    )
    assert "| forward |" in out and "| inverse |" in out
    assert (run / "forward.pt").exists() and (run / "inverse.pt").exists()
    # the app's stage: the best-by-validation weights (every 20 updates and at the last, 50),
    # in the app's normalized space (min-max for the mazes)
    from torchrl_dadp.checkpoints import load_dynamics_checkpoint

    for kind in ("forward", "inverse"):
        _, normalizers, saved = load_dynamics_checkpoint(run / f"{kind}.pt", kind=kind)
        report = saved["extra"]["held_out"]
        assert report["best_step"] in (20, 40, 50) and report["mse_normalized"] > 0
        assert normalizers["observation"].kind == "limits"
        assert f"| {kind} | {report['mse_normalized']:.5f} |" in out


@pytest.mark.parametrize("task", ["maze2d-umaze", "hopper-medium"])
def test_dadp_pipeline_stages_and_skip(tmp_path, task):
    run = tmp_path / "run"
    args = [
        str(ROOT / "examples" / "dadp" / "dadp.py"),
        f"task={task}",
        "preset=smoke",
        "eval.every=3",
        "eval.every_episodes=1",
        "threads=1",
        f"data.cache={tmp_path / 'cache'}",
        f"hydra.run.dir={run}",
    ]
    if task == "maze2d-umaze":  # a named planner beside the variants: an alignment option
        args += [
            "+planners.dadp-f-track={variant: dadp-f, rollout: track, action_mode: inverse}",
            "eval.variants=[diffuser,dadp-f,dadp-i,dadp-f-track]",
            "diffusion.snapshots=[2,5]",  # the compute curve's points (benchmarks/scaling.py)
        ]
    else:  # both energies at once (the paper's combined form), evaluated by the app
        args += ["eval.variants=[diffuser,dadp-f,dadp-i,dadp-fi]"]
    out = _run(args, tmp_path)
    for variant in ("diffuser", "dadp-f", "dadp-i"):
        assert f"| {variant} |" in out
    if task == "maze2d-umaze":
        from torchrl_dadp import load_planner
        from torchrl_dadp.modules import InverseDynamicsActions, ModelRollout

        assert "| dadp-f-track |" in out
    else:
        from torchrl_dadp import load_planner

        assert "| dadp-fi |" in out
        fi = load_planner(run, "dadp-fi")
        assert fi.guide.forward_energy is not None and fi.guide.inverse_energy is not None
        assert fi.guide.beta_forward > 0 and fi.guide.beta_inverse > 0
    if task == "maze2d-umaze":
        named = load_planner(run, "dadp-f-track")
        assert isinstance(named.proposal.x0_hook, ModelRollout) and isinstance(
            named.action_rule, InverseDynamicsActions
        )
        assert (
            load_planner(run, "dadp-f").proposal.x0_hook is None
        )  # the variant keeps the config's settings
        with pytest.raises(ValueError, match="no planner 'dadp-g'"):
            load_planner(run, "dadp-g")
    stages = sorted(p.name for p in (run / "checkpoints").glob("*.pt"))
    assert stages == (
        ["diffusion.pt", "forward.pt", "inverse.pt", "return.pt"]
        if task == "hopper-medium"
        else ["diffusion.pt", "forward.pt", "inverse.pt"]
    )
    assert (run / "checkpoints" / "planner.json").exists()  # what load_planner rebuilds from
    assert (run / "results.md").exists() and (run / "e_eval.png").exists()
    mtimes = {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").glob("*.pt")}
    first = json.loads((run / "results.json").read_text())["variants"]
    log = (run / "dadp.log").read_text()  # what a person reads: announced stages, the table, files
    assert "diffusion model: training" in log and "| dadp-f |" in log and "written in" in log
    assert "evaluation: dadp-i: score" in log
    again_out = _run(args, tmp_path)  # every stage's checkpoint exists: nothing is retrained
    assert "diffusion model: " in again_out and "diffusion.pt exists, skipped" in again_out
    assert {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").glob("*.pt")} == mtimes
    # each variant is evaluated with the same seeded sampling noise, whatever ran before it
    again = json.loads((run / "results.json").read_text())["variants"]
    for variant in ("diffuser", "dadp-f", "dadp-i"):
        assert again[variant]["return_mean"] == first[variant]["return_mean"], variant
        assert again[variant]["plan_check"] == first[variant]["plan_check"], variant
    exp = "dadp_umaze" if task == "maze2d-umaze" else "dadp_Hopper-v5"
    scalars = run / "logs" / f"{exp}_diffusion" / "scalars"
    # the diffusion Trainer logged its loss and the periodic EMA-planner evaluation (at update 3)
    assert list(scalars.glob("loss_diffusion*"))
    score = sorted(scalars.rglob("*score*"))
    rows = [f.read_text().splitlines() for f in score]  # a header, then step,value rows
    assert len(score) == 3 and all(r[0] == "step,score" and r[1].split(",")[0] == "3" for r in rows)
    curve = json.loads((run / "curve.json").read_text())  # the ablation's score-vs-updates curve
    assert sorted(curve) == ["dadp-f", "dadp-i", "diffuser"]
    assert [p["update"] for p in curve["dadp-f"]] == [3] and (run / "curve.png").exists()
    # each VAE stage logged its held-out MSE, kept its best weights, and the results carry it
    for kind in ("forward", "inverse"):
        assert list((run / "logs" / f"{exp}_{kind}" / "scalars").rglob("*mse_normalized*"))
    record = json.loads((run / "results.json").read_text())
    # what produced the numbers: the stack and the kernels torch dispatched to on this CPU
    import torch

    assert record["machine"]["packages"]["torch"] == torch.__version__
    assert record["machine"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    # every variant's plans were checked in the simulator and tabled beside E under the VAEs
    assert (run / "plan_check.png").exists() and "sim MSE raw" in out
    for variant in ("diffuser", "dadp-f", "dadp-i"):
        check = record["variants"][variant]["plan_check"]
        assert check["plans"] >= 2 and check["sim_mse_raw"] > 0
        assert check["vae_e_forward"] > 0 and check["vae_e_inverse"] > 0
        assert ("success_rate" in check) == (task == "maze2d-umaze")
    # the aligned variants are compared with diffuser episode by episode (same episodes and noise)
    assert "paired Δ vs diffuser" in out
    for variant in ("dadp-f", "dadp-i"):
        v, d = record["variants"][variant], record["variants"]["diffuser"]
        diffs = [a - b for a, b in zip(v["scores"], d["scores"])]
        assert v["paired_vs_diffuser"]["mean"] == pytest.approx(sum(diffs) / len(diffs))
    held_out = record["dynamics_held_out"]
    for kind in ("forward", "inverse"):
        report = held_out[kind]
        assert report["best_step"] == 5  # smoke: 5 updates, evaluated at the last
        assert report["mse_normalized"] > 0 and report["mse_raw"] > 0
        assert report["baseline"] == ("copy the state" if kind == "forward" else "mean action")
    # load_planner gives back the planner the app evaluated: the same episodes score the same
    _check_loaded_planner(run, record)
    if task == "hopper-medium":
        _check_guidance_effect(run, tmp_path)
    else:
        _check_snapshots_and_scaling(run, tmp_path)


def _check_snapshots_and_scaling(run, tmp_path):
    """diffusion.snapshots kept the EMA model at updates 2 and 5 (5: the finished one), which
    load_planner(snapshot=) plans with and benchmarks/scaling.py measures."""
    import torch

    from torchrl_dadp import load_planner
    from torchrl_dadp.checkpoints import load_diffusion_checkpoint, snapshot_path, snapshots_of

    assert snapshots_of(run) == [2, 5]
    final, _, _ = load_diffusion_checkpoint(run / "checkpoints" / "diffusion.pt")
    at5, _, ckpt = load_diffusion_checkpoint(snapshot_path(run / "checkpoints", 5))
    at2, _, _ = load_diffusion_checkpoint(snapshot_path(run / "checkpoints", 2))
    assert ckpt["extra"]["update"] == 5
    assert all(
        torch.equal(a, b) for a, b in zip(final.state_dict().values(), at5.state_dict().values())
    )
    assert not all(
        torch.equal(a, b) for a, b in zip(final.state_dict().values(), at2.state_dict().values())
    )
    planner = load_planner(run, "diffuser", snapshot=2)
    assert all(
        torch.equal(a, b)
        for a, b in zip(planner.proposal.model.state_dict().values(), at2.state_dict().values())
    )
    with pytest.raises(FileNotFoundError, match=r"no snapshot at update 3 \(this run has \[2, 5\]"):
        load_planner(run, "diffuser", snapshot=3)
    out = tmp_path / "scaling.json"
    args = [str(ROOT / "benchmarks" / "scaling.py"), "measure", str(run), "--out", str(out)]
    args += ["--episodes", "2", "--validation-episodes", "0", "--windows", "6", "--threads", "1"]
    args += ["--rows", "diffuser", "diffuser/inverse", "--check-plans", "2", "--updates", "2", "5"]
    _run(args, tmp_path)
    record = json.loads(out.read_text())
    assert sorted(record["points"], key=int) == ["2", "5"]
    for point in record["points"].values():
        for where in ("train", "heldout"):
            probe = point["probes"][where]
            assert probe["windows"] == 6 and probe["first_step"] > 0 and probe["sim_e"] > 0
            assert 0 < probe["first_step_data"] < 0.2  # the data moves a few centimetres a step
        assert sorted(point["report"]) == ["diffuser", "diffuser/inverse"]
        assert len(point["report"]["diffuser"]["scores"]) == 2
    # an identical second call measures nothing again
    mtime = out.stat().st_mtime_ns
    _run(args, tmp_path)
    assert out.stat().st_mtime_ns == mtime and json.loads(out.read_text()) == record
    table = tmp_path / "scaling.md"
    _run(
        [str(ROOT / "benchmarks" / "scaling.py"), "report", str(out), "--out", str(table)], tmp_path
    )
    text = table.read_text()
    assert "| 5 | diffuser/inverse |" in text and table.with_suffix(".png").exists()


def _check_guidance_effect(run, tmp_path):
    """sota-check/guidance_effect.py on the run: β = 0 is its own reference, a large β moves the plans."""
    (data,) = (tmp_path / "cache").glob("Hopper-v5-*.hdf5")  # the smoke preset: random-level data
    out = _run(
        [
            str(ROOT / "sota-check" / "guidance_effect.py"),
            str(run),
            f"--data={data}",
            "--states=4",
            "--betas",
            "1000",
            f"--out={tmp_path / 'effect.md'}",
        ],
        tmp_path,
    )
    rows = {
        line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
        for line in out.splitlines()
        if line.startswith("| dadp") or line.startswith("| diffuser")
    }
    assert sorted(rows) == ["dadp-f", "dadp-i", "diffuser"]
    # columns: β, sim E, E_F, E_I, Δa_0, Δplan, non-finite plans
    assert rows["diffuser"][0] == "0" and rows["diffuser"][-3:] == ["0", "0", "0 of 4"]
    for variant in ("dadp-f", "dadp-i"):
        beta, *values, diverged = rows[variant]
        assert beta == "1000" and diverged.endswith("of 4"), rows[variant]
        if diverged == "0 of 4":
            assert float(values[-1]) > 0 and all(float(c) >= 0 for c in values[:3]), rows[variant]
    assert "| dadp-f | 1000 |" in (tmp_path / "effect.md").read_text()


def _check_loaded_planner(run, record):
    import functools

    import torch
    from omegaconf import OmegaConf

    from torchrl_dadp import load_planner
    from torchrl_dadp.envs import EvalTask, evaluate_batched

    cfg = OmegaConf.create(record["config"])
    task = EvalTask.from_config(cfg)
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        for variant in ("diffuser", "dadp-f"):
            planner = load_planner(run, variant)
            assert planner.horizon == cfg.data.horizon
            assert planner.replan_every == cfg.planner.replan_every
            assert planner.action_mode == cfg.planner.action_mode
            assert (planner.guide is not None and planner.guide.beta_forward > 0) == (
                variant == "dadp-f"
            )
            torch.manual_seed(cfg.eval.seed)  # the app's common random numbers
            summary, _ = evaluate_batched(
                functools.partial(task.make_env, None),
                planner,
                num_episodes=cfg.eval.episodes,
                max_steps=task.max_steps,
                score_name=task.score_name,
                seed=cfg.eval.seed,
            )
            want = record["variants"][variant]["return_mean"]
            assert summary["return_mean"] == pytest.approx(want, rel=1e-4, abs=1e-4), variant
    finally:
        torch.set_num_threads(threads)
    # another horizon than the training one warns; unknown settings and folders are errors
    with pytest.warns(
        UserWarning,
        match=f"planning horizon 32 differs from the training horizon {cfg.data.horizon}",
    ):
        assert load_planner(run, "dadp-i", horizon=32).horizon == 32
    with pytest.raises(ValueError, match=r"unknown entries \['depth'\]"):
        load_planner(run, "dadp-f", depth=3)
    with pytest.raises(FileNotFoundError, match="no planner.json there or in its checkpoints/"):
        load_planner(run / "logs", "dadp-f")
    # a run evaluated only under a tag (eval.tag=...) loads by that tag
    tagged = run.parent / "tagged"
    shutil.copytree(run / "checkpoints", tagged / "checkpoints")
    (tagged / "checkpoints" / "planner.json").rename(tagged / "checkpoints" / "planner_fast.json")
    assert load_planner(tagged, "dadp-f", tag="fast").horizon == cfg.data.horizon
    with pytest.raises(FileNotFoundError, match="no planner_slow.json there"):
        load_planner(tagged, "dadp-f", tag="slow")


# the paper's tasks; task/gym.yaml is a user's own env (test/test_own_env.py)
DADP_TASKS = sorted(
    p.stem for p in (ROOT / "examples" / "dadp" / "task").glob("*.yaml") if p.stem != "gym"
)


def _compose(overrides):
    return example_config("dadp", overrides)


def test_dadp_task_group_is_complete():
    mazes = [f"{k}-{m}" for k in ("maze2d", "multi2d") for m in ("umaze", "medium", "large")]
    mujoco = [
        f"{e}-{d}"
        for e in ("hopper", "walker2d", "halfcheetah")
        for d in ("medium", "medium-replay", "medium-expert")
    ]
    assert DADP_TASKS == sorted(mazes + mujoco)


@pytest.mark.parametrize("task", DADP_TASKS)
def test_dadp_paper_preset_has_the_paper_settings(task):
    cfg = _compose([f"task={task}", "preset=paper"])
    if task.startswith(("maze2d", "multi2d")):
        maze = task.split("-")[1]
        # Diffuser's Maze2D horizons and diffusion steps (the paper defers to them)
        assert (cfg.data.horizon, cfg.diffusion.num_steps) == {
            "umaze": (128, 64),
            "medium": (256, 256),
            "large": (384, 256),
        }[maze]
        assert cfg.env.multi_goal == task.startswith("multi2d")
        assert not cfg.return_model.enabled
        # Diffuser's maze2d config: tau^0 with clipping; Multi2D trains on the goal-departure cuts
        assert (cfg.diffusion.prediction_type, cfg.diffusion.clip_denoised) == ("sample", True)
        assert cfg.data.goal_segmentation and not cfg.data.pad
    else:
        assert cfg.diffusion.num_steps == 20  # App. C: N = 20
        assert cfg.return_model.enabled and cfg.guidance.lam == 0.9
        assert cfg.data.level == task.split("-", 1)[1]
        # Diffuser's locomotion denoiser predicts τ^0, unclipped (test_top_step_gain_of_a_prediction_error)
        assert (cfg.diffusion.prediction_type, cfg.diffusion.clip_denoised) == ("sample", False)
        # Diffuser's halfcheetah override: horizon 4, dim_mults (1, 4, 8), attention
        cheetah = task.startswith("halfcheetah")
        assert cfg.data.horizon == (4 if cheetah else 32)
        assert list(cfg.diffusion.dim_mults) == ([1, 4, 8] if cheetah else [1, 2, 4, 8])
        assert cfg.diffusion.attention == cheetah
    # App. C.1 optimizers, Diffuser's trainer: 2 accumulated batches, EMA every 10 from update 2000
    assert (cfg.diffusion.lr, cfg.diffusion.batch_size) == (2e-4, 32)
    assert cfg.diffusion.gradient_accumulate_every == 2
    assert (cfg.diffusion.ema_decay, cfg.diffusion.ema_update_every) == (0.995, 10)
    assert cfg.diffusion.ema_start_step == 2000
    assert (cfg.dynamics.lr, cfg.dynamics.batch_size, cfg.dynamics.latent_dim) == (1e-3, 64, 32)
    assert cfg.eval.episodes >= 20


@pytest.mark.parametrize("task", ["multi2d-umaze", "maze2d-umaze"])
def test_maze_tasks_train_on_long_goal_departure_segments(task, tmp_path):
    """Diffuser's maze2d_set_terminals for Maze2D and Multi2D alike: at the task's horizon (128) at
    least 90 % of the generated steps lie in some training window (cutting at every goal switch
    left 6.7 %)."""
    from torchrl_dadp.data.generation.maze2d import generate_maze2d

    cfg = _compose([f"task={task}", "preset=paper"])
    utils = example_utils("dadp")
    arrays, _ = generate_maze2d("umaze", steps=100_000, seed=0, progress=False)
    stats = utils.make_replay_buffer(cfg, arrays).metadata["windows"]
    assert stats["horizon"] == 128
    assert stats["usable_steps"] >= 0.9 * stats["steps"], stats
    assert stats["windows"] >= 0.6 * stats["steps"], stats


def test_dadp_presets_override_the_task():
    paper = _compose(["task=hopper-medium", "preset=paper"])
    cpu = _compose(["task=hopper-medium", "preset=cpu"])
    smoke = _compose(["task=hopper-medium", "preset=smoke"])
    assert paper.diffusion.steps > cpu.diffusion.steps > smoke.diffusion.steps
    assert smoke.data.level == "random"


def test_dadp_planner_sections_are_the_planner_spec():
    """``planner:``, ``guidance:`` and ``alignment:`` are a structured config of PlannerSpec's
    fields at their defaults: every field in exactly one section (or read from data / env / eval),
    each settable without "+", an unknown name refused before the app runs."""
    import dataclasses

    from hydra.core.config_store import ConfigStore
    from hydra.errors import ConfigCompositionException

    from torchrl_dadp.modules import PlannerSpec

    utils = example_utils("dadp")
    defaults = {f.name: f.default for f in dataclasses.fields(PlannerSpec)}
    sections = utils.PLANNER_SECTIONS
    listed = [key for keys in sections.values() for key in keys]
    assert len(listed) == len(set(listed))
    assert set(defaults) - set(listed) == {"horizon", "goal_key", "seed"}
    utils.register_planner_schema()
    schema = ConfigStore.instance().repo[f"{utils.PLANNER_SCHEMA}.yaml"].node
    for section, keys in sections.items():
        assert list(schema[section]) == list(keys), section
        for key in keys:
            expected = defaults[key]
            expected = list(expected) if isinstance(expected, tuple) else expected
            assert schema[section][key] == expected, f"{section}.{key}"
    # task/maze2d-umaze.yaml's planner settings (preset=paper adds none); the rest are the spec's
    spec = utils.make_planner_spec(_compose(["task=maze2d-umaze", "preset=paper"]))
    task = dict(alpha=1.0, lam=0.0, beta=0.1, action_mode="track", replan_every=None)
    assert spec == PlannerSpec(
        horizon=128, goal_key="desired_goal", seed=spec.seed, num_candidates=1, **task
    )
    changed = _compose(["guidance.beta_forward=0.25", "alignment.rollout_steps=3"])
    assert utils.make_planner_spec(changed).beta_forward == 0.25
    assert utils.make_planner_spec(changed).rollout_steps == 3
    with pytest.raises(ConfigCompositionException, match="planner.replan_evry"):
        _compose(["planner.replan_evry=2"])
    # forced in with "+", a name the spec lacks fails when the app reads its settings
    with pytest.raises(ValueError, match=r"unknown entries \['bta'\]; expected names from"):
        utils.make_planner_spec(_compose(["+guidance.bta=1"]))


# CQL's and BC's app runs are the IQL run's path with another TorchRL loss: CQL's loss and optimizer
# groups are built in process by test_td3bc_updates_the_actor_and_targets_every_second_update, BC is
# TorchRL's BCLoss on TD3+BC's actor (slow: pytest -m slow runs both)
@pytest.mark.parametrize(
    "algo",
    [
        "iql",
        pytest.param("cql", marks=pytest.mark.slow),
        "td3bc",
        pytest.param("bc", marks=pytest.mark.slow),
        "diffusion_bc",
        "fql",
        "mppi",
        "cem",
    ],
)
def test_offline_baselines_share_the_dadp_data(tmp_path, algo):
    cache = tmp_path / "cache"
    args = [
        str(ROOT / "examples" / "baselines" / "offline.py"),
        f"algo={algo}",
        "threads=1",
        "data.steps=5000",
        f"data.cache={cache}",
        "optim.steps=10",
        "optim.batch_size=32",
        "algo.vae_steps=10" if algo in ("mppi", "cem") else "network.layers=1",
        "eval.episodes=2",
        "env.max_episode_steps=10",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    out = _run(args, tmp_path)
    assert f"| {algo} |" in out
    record = json.loads((tmp_path / "run" / "results.json").read_text())
    assert record["episodes"] == 2 and record["score_name"] == "maze2d-umaze-pointmaze"
    import mujoco

    assert record["machine"]["packages"]["mujoco"] == mujoco.__version__
    # the score is the episode return normalized by our env's references, D4RL's constants beside it
    from torchrl_dadp.data import normalized_score

    assert record["score_mean"] == pytest.approx(
        normalized_score(record["score_name"], record["return_mean"])
    )
    assert record["d4rl_score"] == pytest.approx(
        normalized_score("maze2d-umaze-v1", record["return_mean"])
    )
    # the very file the DADP example generates and reads (same generator, size, seed), and the
    # hidden lock file that lets two jobs share one cache (docs/reliability.md)
    assert sorted(p.name for p in cache.iterdir()) == [
        ".maze2d-umaze-5000-seed0.hdf5.lock",
        "maze2d-umaze-5000-seed0.hdf5",
    ]


def test_baselines_refuse_multi2d_and_mppi_on_mujoco(tmp_path):
    from hydra import compose, initialize_config_dir

    baseline_utils = example_utils("baselines")
    with initialize_config_dir(str(ROOT / "examples" / "baselines"), version_base="1.3"):
        cfg = compose("config", overrides=["env.multi_goal=true"])
        with pytest.raises(ValueError, match="single-task"):
            baseline_utils.make_replay_buffer(cfg)
        cfg = compose("config", overrides=["task=hopper-medium", "algo=mppi"])
        with pytest.raises(ValueError, match="known reward"):
            baseline_utils.make_mppi(cfg, None, None, None)


def test_sota_collect_pools_seeds_beside_the_paper(tmp_path):
    runs = tmp_path / "runs"
    for seed, score in ((0, 10.0), (1, 20.0)):
        folder = runs / "maze2d-umaze" / f"seed{seed}"
        folder.mkdir(parents=True)
        variants = {
            v: {
                "score_mean": score + k,
                "score_se": 1.0,
                "d4rl_score": 2 * score,
                "seconds_per_step": 0.01,
            }
            for k, v in enumerate(("diffuser", "dadp-f", "dadp-i"))
        }
        record = {"score_name": "maze2d-umaze-pointmaze", "variants": variants}
        (folder / "results.json").write_text(json.dumps(record))
        (folder / "results_k_4.json").write_text(json.dumps(record))
        curve = {
            v: [{"update": 100, "score": score + k, "se": 1.0}] for k, v in enumerate(variants)
        }
        (folder / "curve.json").write_text(json.dumps(curve))
        (runs / "maze2d-umaze" / "td3bc" / f"seed{seed}").mkdir(parents=True)
        (runs / "maze2d-umaze" / "td3bc" / f"seed{seed}" / "results.json").write_text(
            json.dumps({"score_mean": 30.0 + 10 * seed, "score_se": 2.0, "d4rl_score": 40.0})
        )
    (runs / "maze2d-umaze" / "iql").mkdir()
    (runs / "maze2d-umaze" / "iql" / "results.json").write_text(
        json.dumps({"score_mean": 3.0, "score_se": 0.5, "d4rl_score": 4.0})
    )
    out = tmp_path / "t1.md"
    _run([str(ROOT / "sota-check" / "collect.py"), "table1", str(runs), str(out)], tmp_path)
    text = out.read_text()
    assert (
        "| maze2d-umaze | Diffuser | 15.0 ± 5.0 (2 seeds) | 30.0 ± 10.0 (2 seeds) | 113.9 |" in text
    )
    assert "| maze2d-umaze | DADP-I | 17.0 ± 5.0 (2 seeds) |" in text
    assert "| maze2d-umaze | IQL | 3.0 ± 0.5 | 4.0 | 47.4 |" in text
    assert "| maze2d-umaze | TD3+BC | 35.0 ± 5.0 (2 seeds) |" in text  # baselines pooled alike
    assert "maze2d-large" not in text  # no runs, no rows
    _run(
        [str(ROOT / "sota-check" / "collect.py"), "table3", str(runs), str(tmp_path / "t3.md")],
        tmp_path,
    )
    assert "| maze2d-umaze | 15.0 ± 5.0 (2 seeds) / 113.9 |" in (tmp_path / "t3.md").read_text()
    _run(
        [str(ROOT / "sota-check" / "collect.py"), "sweep", str(runs), str(tmp_path / "f6.md")],
        tmp_path,
    )
    assert (tmp_path / "f6.png").exists() and "| maze2d-umaze | k_4 | dadp-f |" in (
        tmp_path / "f6.md"
    ).read_text()
    _run(
        [str(ROOT / "sota-check" / "collect.py"), "curve", str(runs), str(tmp_path / "c.md")],
        tmp_path,
    )
    assert (tmp_path / "c.png").exists()
    assert (
        "| maze2d-umaze | 100 | 15.0 ± 5.0 (2 seeds) | 16.0 ± 5.0 (2 seeds) | 17.0 ± 5.0 (2 seeds) |"
        in (tmp_path / "c.md").read_text()
    )


def test_ddp_training_with_gloo_keeps_ranks_in_sync(tmp_path):
    """torchrun, 2 CPU processes (gloo): different windows per rank, averaged gradients, equal weights."""
    import torch

    out = tmp_path / "diffusion.pt"
    _run(
        [
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            "29533",
            str(ROOT / "examples" / "ddp" / "train_diffusion_ddp.py"),
            "--data-steps",
            "3000",
            "--cache",
            str(tmp_path / "cache"),
            "--horizon",
            "16",
            "--dim",
            "8",
            "--dim-mults",
            "1",
            "2",
            "--num-steps",
            "4",
            "--steps",
            "5",
            "--batch-size",
            "4",
            "--out",
            str(out),
            "--save-every-rank",
        ],
        tmp_path,
    )
    from torchrl_dadp.checkpoints import load_diffusion_checkpoint

    load_diffusion_checkpoint(out)  # rank 0's checkpoint is a normal diffusion checkpoint
    ranks = [torch.load(f"{out}.rank{r}", weights_only=True) for r in (0, 1)]
    for part in ("model", "ema"):
        for k, v in ranks[0][part].items():
            assert torch.equal(v, ranks[1][part][k]), (part, k)
    torch.manual_seed(0)
    from torchrl_dadp.modules import TemporalUnet

    init = TemporalUnet(6, dim=8, dim_mults=(1, 2)).state_dict()
    trained = {k.removeprefix("denoiser."): v for k, v in ranks[0]["model"].items()}
    assert any(not torch.equal(v, trained[k]) for k, v in init.items() if k in trained)


if __name__ == "__main__":
    pytest.main([__file__, "--capture", "no", "--exitfirst"] + sys.argv[1:])


def test_train_dynamics_tasks():
    """Table 4's rows: Maze2D mazes and MuJoCo env-level pairs; anything else names what is expected."""
    utils = example_utils("dynamics")
    assert utils.parse_task("maze2d-large") == ("maze2d", "large", "")
    assert utils.parse_task("hopper-medium-replay") == ("locomotion", "Hopper-v5", "medium-replay")
    assert utils.parse_task("halfcheetah-medium") == ("locomotion", "HalfCheetah-v5", "medium")
    for bad in ("hopper-fast", "ant-medium", "maze2d"):
        with pytest.raises(ValueError, match="data.task"):
            utils.parse_task(bad)


def test_td3bc_updates_the_actor_and_targets_every_second_update(tmp_path):
    """TorchRL's td3_bc recipe: separate Adams, the critic every update, the actor and the target
    networks every policy_delay = 2 updates; the schedule resumes from the trainer checkpoint."""
    import torch
    from omegaconf import OmegaConf

    from torchrl_dadp.data import load_offline_dataset
    from torchrl_dadp.data.generation.maze2d import generate_maze2d
    from torchrl_dadp.envs import make_maze2d_env
    from torchrl_dadp.trainers import make_offline_trainer

    utils = example_utils("baselines")
    cfg = OmegaConf.create(
        {
            "algo": {
                "name": "td3bc",
                "alpha": 2.5,
                "policy_noise": 0.2,
                "noise_clip": 0.5,
                "actor_lr": 3e-4,
                "critic_lr": 1e-3,
                "adam_eps": 1e-4,
                "policy_delay": 2,
            },
            "network": {"hidden": 16, "layers": 2},
            "optim": {"gamma": 0.99, "tau": 0.005},
        }
    )
    env = make_maze2d_env("umaze")
    arrays, _ = generate_maze2d("umaze", steps=2000, seed=0, progress=False)
    rb = load_offline_dataset(arrays)
    loss, _, updater = utils.make_loss(cfg, 4, env.action_spec)
    env.close()
    targets = []
    step = updater.step
    updater.step = lambda: targets.append(1) or step()
    groups = utils.make_optimizer_groups(cfg, loss)
    assert groups[1] == 2 and [g.name for g in groups[0]] == ["critic", "actor"]
    kwargs = dict(batch_size=8, horizon=None, lr=0.0, progress_bar=False, save_file=tmp_path / "t")
    actor = [p.clone() for p in loss.actor_network_params.values(True, True)]
    trainer = make_offline_trainer(
        loss,
        rb,
        steps=5,
        target_updater=updater,
        optimizer_groups=groups[0],
        target_every=2,
        **kwargs,
    )
    trainer.train()
    critic_opt, actor_opt = (g.optimizer for g in groups[0])
    assert {int(s["step"]) for s in critic_opt.state.values()} == {5}
    assert {int(s["step"]) for s in actor_opt.state.values()} == {3}  # updates 0, 2, 4
    assert critic_opt.param_groups[0]["lr"] == 1e-3 and actor_opt.param_groups[0]["eps"] == 1e-4
    assert len(targets) == 3
    assert any(
        not torch.equal(a, b) for a, b in zip(actor, loss.actor_network_params.values(True, True))
    )
    # resumed: the update counter and both Adams come back
    loss2, _, updater2 = utils.make_loss(cfg, 4, make_maze2d_env("umaze").action_spec)
    groups2 = utils.make_optimizer_groups(cfg, loss2)
    resumed = make_offline_trainer(
        loss2,
        rb,
        steps=6,
        target_updater=updater2,
        optimizer_groups=groups2[0],
        target_every=2,
        **kwargs,
    )
    assert resumed.optimization_stepper.updates == 5
    resumed.train()
    assert {int(s["step"]) for s in groups2[0][1].optimizer.state.values()} == {
        3
    }  # update 5: no actor
    assert {int(s["step"]) for s in groups2[0][0].optimizer.state.values()} == {6}
    # CQL's critic group trains the conservative term too; its BC warm-start entry is left out
    cql = OmegaConf.merge(
        cfg, {"algo": {"name": "cql", "temperature": 1.0, "min_q_weight": 5.0, "alpha_lr": 3e-4}}
    )
    loss3, _, _ = utils.make_loss(cql, 4, make_maze2d_env("umaze").action_spec)
    keys = {g.name: tuple(g.loss_keys) for g in utils.make_optimizer_groups(cql, loss3)[0]}
    assert keys == {
        "actor": ("loss_actor",),
        "critic": ("loss_qvalue", "loss_cql"),
        "alpha": ("loss_alpha",),
    }


def _torchrl_algo(name: str, **algo):
    """The baselines app's loss, policy and target updater of ``algo=name`` on U-Maze's sizes
    (4 observations, 2 actions in [-1, 1]), small networks."""
    from omegaconf import OmegaConf

    from torchrl_dadp.envs import make_maze2d_env

    defaults = {
        "diffusion_bc": {"num_steps": 20},
        "fql": {
            "alpha": 100.0,
            "flow_steps": 10,
            "q_aggregation": "mean",
            "normalize_q_loss": False,
        },
    }[name]
    cfg = OmegaConf.create(
        {
            "algo": {"name": name, **defaults, **algo},
            "network": {"hidden": 32, "layers": 2},
            "optim": {"gamma": 0.99, "tau": 0.005},
        }
    )
    env = make_maze2d_env("umaze")
    spec = env.action_spec
    env.close()
    return (*example_utils("baselines").make_loss(cfg, 4, spec), spec)


def _fit(loss, batch, steps, lr=3e-3):
    import torch

    opt = torch.optim.Adam(loss.parameters(), lr=lr)
    for _ in range(steps):
        out = loss(batch.clone())
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        opt.zero_grad()
        total.backward()
        opt.step()
    return out


def test_torchrl_diffusion_policy_reproduces_a_batch_it_has_overfit():
    """TorchRL's DiffusionActor trained by DiffusionBCLoss on 4 (observation, action) pairs: the
    app's deterministic evaluation (the reverse chain from a zero latent, no noise) returns those
    actions, within the action bounds; untrained, it does not."""
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    torch.manual_seed(0)
    loss, policy, updater, spec = _torchrl_algo("diffusion_bc")
    assert updater is None
    obs, act = torch.randn(4, 4), torch.rand(4, 2) * 1.6 - 0.8

    def error():
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = policy(TensorDict({"observation": obs}, [4]))["action"]
        assert spec.is_in(out)
        return (out - act).abs()

    before = error()
    _fit(loss, TensorDict({"observation": obs, "action": act}, [4]), 2000, lr=1e-3)
    after = error()
    assert before.mean() > 0.3 and after.mean() < 0.05 and after.max() < 0.15, (before, after)
    # algo.sample=true: the chain sampled from noise although the evaluation is DETERMINISTIC
    sampled = example_utils("baselines").SampledPolicy(policy)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        draws = [sampled(TensorDict({"observation": obs}, [4]))["action"] for _ in range(2)]
    assert not torch.equal(*draws) and all(spec.is_in(d) for d in draws)
    assert error().max() == after.max()  # the plain policy: deterministic still


def test_fql_distils_its_flow_policy_and_its_critics_learn_the_terminal_reward():
    """FQLLoss as the app builds it, on 8 terminal transitions: the one-step actor comes close to
    the flow policy for the same noise (the distillation term, alpha 100), and both critics to the
    reward (a terminal step's TD target is its reward, in closed form)."""
    import torch
    from tensordict import TensorDict

    torch.manual_seed(0)
    loss, policy, updater, _ = _torchrl_algo("fql")
    n = 8
    obs, act, reward = torch.randn(n, 4), torch.rand(n, 2) * 1.6 - 0.8, torch.rand(n, 1)
    done = torch.ones(n, 1, dtype=torch.bool)
    nxt = {"observation": torch.randn(n, 4), "reward": reward, "done": done, "terminated": done}
    batch = TensorDict({"observation": obs, "action": act, "next": nxt}, [n])
    noise = torch.randn(n, 2)
    probe = TensorDict({"observation": obs, "noise": noise}, [n])

    def gap():
        with torch.no_grad(), loss.flow_policy_params.to_module(loss.flow_policy):
            flow = loss.flow_policy(probe.clone())["action"]
        with torch.no_grad():
            return (policy(probe.clone())["action"] - flow).abs().max().item()

    before = gap()
    _fit(loss, batch, 300)
    assert gap() < before / 3, (before, gap())
    with torch.no_grad():
        q = loss.qvalue_vmap(batch.select("observation", "action"), loss.qvalue_network_params)
    torch.testing.assert_close(q["state_action_value"], reward.expand(2, n, 1), atol=0.1, rtol=0)


@pytest.mark.parametrize("algo", ["diffusion_bc", "fql"])
def test_a_torchrl_algo_resumes_to_the_weights_of_a_straight_run(tmp_path, algo):
    import torch

    from torchrl_dadp.data import load_offline_dataset
    from torchrl_dadp.data.generation.maze2d import generate_maze2d
    from torchrl_dadp.trainers import make_offline_trainer

    arrays, _ = generate_maze2d("umaze", steps=1000, seed=0, progress=False)
    rb = load_offline_dataset(arrays)

    def train(steps, folder):
        torch.manual_seed(0)
        loss, _, updater, _ = _torchrl_algo(algo)
        make_offline_trainer(
            loss,
            rb,
            batch_size=16,
            horizon=None,
            steps=steps,
            lr=1e-3,
            target_updater=updater,
            progress_bar=False,
            save_file=tmp_path / folder,
            save_interval=2,
        ).train()
        return loss.state_dict()

    straight = train(4, "straight")
    train(2, "resumed")
    resumed = train(4, "resumed")
    assert straight.keys() == resumed.keys()
    for key in straight:
        assert torch.equal(straight[key], resumed[key]), key


def test_logger_backend_is_checked_before_training():
    import importlib.util

    utils = example_utils("dadp")
    with pytest.raises(ValueError, match="logger.backend='mlflowx': expected one of"):
        utils.check_config(_compose(["logger.backend=mlflowx"]))
    if importlib.util.find_spec("tensorboard") is None:
        with pytest.raises(ValueError, match="needs the optional 'tensorboard' package"):
            utils.check_config(_compose(["logger.backend=tensorboard"]))
    utils.check_config(_compose(["logger.backend=none"]))


def test_apps_take_a_device():
    import torch

    for example in ("dadp", "baselines"):
        with open(ROOT / "examples" / example / "config.yaml") as f:
            assert "\ndevice: auto" in f.read(), example
    utils = example_utils("dadp")
    assert utils.make_device(_compose(["device=cpu"])) == torch.device("cpu")
    auto = utils.make_device(_compose([]))
    assert auto.type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="device='tpu9': not a torch device"):
        utils.make_device(_compose(["device=tpu9"]))
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device='cuda': CUDA is not available"):
            utils.make_device(_compose(["device=cuda"]))
