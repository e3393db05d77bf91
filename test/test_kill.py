"""SIGKILL at any point of a run, the same command again: the run ends as an uninterrupted one.

Each killed run dies at one point chosen by ``test/kill_at.py`` (inside an update, while a trainer
state is staged, between the two renames that publish it, while a component checkpoint is
written), in every stage (both VAEs, J, the diffusion model; a baseline's one stage); the next
run resumes, and the last ends with weights and evaluation returns equal to the last bit to
those of a run never killed (same seed and threads: deterministic on the CPU).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
KILL_AT = Path(__file__).resolve().parent / "kill_at.py"


def _run(args, cwd, point=None):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    env.pop("PYTEST_CURRENT_TEST", None)
    command = [sys.executable, *([str(KILL_AT), point] if point else []), *args]
    out = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    if point is None:
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    else:
        assert out.returncode == -signal.SIGKILL, (
            f"{point}: expected a SIGKILL, got exit status {out.returncode}\n"
            + out.stdout[-2000:]
            + out.stderr[-2000:]
        )
    return out


def _tensors(tree, prefix=""):
    if isinstance(tree, torch.Tensor):
        yield prefix, tree
    elif isinstance(tree, dict):
        for k, v in tree.items():
            yield from _tensors(v, f"{prefix}/{k}")


def _same_weights(a: Path, b: Path):
    x = dict(_tensors(torch.load(a, weights_only=True)))
    y = dict(_tensors(torch.load(b, weights_only=True)))
    assert x.keys() == y.keys() and x, a.name
    for k, v in x.items():
        assert torch.equal(v, y[k]), (a.name, k)


def _returns(run: Path) -> dict:
    variants = json.loads((run / "results.json").read_text())["variants"]
    return {v: s["return_mean"] for v, s in variants.items()}


def test_dadp_survives_sigkill_in_every_stage_and_during_writes(tmp_path):
    def args(run):
        return [
            str(ROOT / "examples" / "dadp" / "dadp.py"),
            "preset=smoke",
            "threads=1",
            "return_model.enabled=true",
            "dynamics.steps=8",
            "return_model.steps=8",
            "diffusion.steps=8",
            "checkpoint_interval=2",
            "eval.variants=[diffuser,dadp-f]",
            f"data.cache={tmp_path / 'cache'}",
            f"hydra.run.dir={run}",
        ]

    straight, killed = tmp_path / "straight", tmp_path / "killed"
    _run(args(straight), tmp_path)
    points = [
        "update:forward:5",  # forward VAE mid-stage
        "staged:inverse:2",  # inverse VAE: its second save staged, not published
        "publish:return:2",  # J: the last state moved aside, the new one not in place
        "write:diffusion.pt",  # the finished diffusion model half-written
    ]
    for point in points:
        _run(args(killed), tmp_path, point)
    ckpt = killed / "checkpoints"
    assert not (ckpt / "diffusion.pt").exists()  # the last kill left no checkpoint
    assert list(ckpt.glob(".diffusion.pt.*.tmp"))  # ... only its temporary
    _run(args(killed), tmp_path)
    for name in ("forward.pt", "inverse.pt", "return.pt", "diffusion.pt"):
        _same_weights(straight / "checkpoints" / name, ckpt / name)
    assert _returns(killed) == _returns(straight)
    leftovers = sorted(p.name for p in ckpt.iterdir() if p.name.startswith("."))
    assert not leftovers, leftovers  # no staging folder, backup or temporary stays behind
    assert not list(ckpt.glob("*_trainer"))  # each finished stage dropped its trainer state


def test_a_baseline_survives_sigkill_mid_training_and_mid_save(tmp_path):
    def args(run):
        return [
            str(ROOT / "examples" / "baselines" / "offline.py"),
            "algo=iql",
            "threads=1",
            "data.steps=5000",
            f"data.cache={tmp_path / 'cache'}",
            "optim.steps=12",
            "optim.batch_size=32",
            "network.layers=1",
            "checkpoint_interval=2",
            "eval.episodes=2",
            "env.max_episode_steps=10",
            f"hydra.run.dir={run}",
        ]

    straight, killed = tmp_path / "straight", tmp_path / "killed"
    _run(args(straight), tmp_path)
    for point in ("update:iql:5", "publish:iql:3"):
        _run(args(killed), tmp_path, point)
    _run(args(killed), tmp_path)
    a = json.loads((straight / "results.json").read_text())
    b = json.loads((killed / "results.json").read_text())
    assert a["return_mean"] == b["return_mean"] and a["scores"] == b["scores"]
    assert not sorted(p.name for p in killed.iterdir() if p.name.startswith(".iql_trainer"))


def test_ddp_training_resumes_under_torchrun_after_a_kill(tmp_path):
    """torchrun, 2 gloo processes: both ranks SIGKILLed after update 5 (a lost node ends the whole
    group), the same command again resumes every rank from rank 0's trainer state (each rank's
    own RNG streams) and ends with the weights of a run never killed."""

    def args(folder, point=None):
        script = str(ROOT / "examples" / "ddp" / "train_diffusion_ddp.py")
        return [
            "-m",
            "torch.distributed.run",
            "--standalone",
            "--nproc_per_node",
            "2",
            *([str(KILL_AT), point] if point else []),
            script,
            *["--data-steps", "3000", "--cache", str(tmp_path / "cache"), "--horizon", "16"],
            *["--dim", "8", "--dim-mults", "1", "2", "--num-steps", "4", "--steps", "9"],
            *["--batch-size", "4", "--save-interval", "2", "--out", str(folder / "diffusion.pt")],
            "--save-every-rank",
        ]

    def torchrun(folder, point=None):
        folder.mkdir(exist_ok=True)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
        env.pop("PYTEST_CURRENT_TEST", None)
        command = [sys.executable, *args(folder, point)]
        return subprocess.run(
            command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
        )

    straight, killed = tmp_path / "straight", tmp_path / "killed"
    out = torchrun(straight)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "training from update 0" in out.stdout and "resuming" not in out.stdout
    out = torchrun(killed, "update:diffusion:5")
    assert out.returncode != 0 and not (killed / "diffusion.pt").exists(), out.stderr[-3000:]
    assert (killed / "diffusion_trainer").exists()  # saved before the kill
    out = torchrun(killed)
    assert out.returncode == 0, out.stderr[-3000:]
    # one line, from rank 0: where it resumes from and at which update (the last state saved)
    assert out.stdout.count("resuming from") == 1, out.stdout[-2000:]
    resumed = re.search(
        rf"resuming from {killed / 'diffusion_trainer'} after (\d) of 9 updates", out.stdout
    )
    assert resumed and 1 <= int(resumed[1]) <= 5, out.stdout[
        -2000:
    ]  # a state saved before the kill
    _same_weights(straight / "diffusion.pt", killed / "diffusion.pt")
    for rank in (0, 1):
        _same_weights(straight / f"diffusion.pt.rank{rank}", killed / f"diffusion.pt.rank{rank}")
