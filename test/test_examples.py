"""Smoke tests of the example scripts with tiny settings (seconds each)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_sac_checkpoints_and_replay(tmp_path):
    run = tmp_path / "sac"
    _run(
        [
            str(ROOT / "examples" / "sac" / "sac.py"),
            "collector.total_frames=1200",
            "collector.init_random_frames=400",
            "collector.frames_per_batch=300",
            "checkpoint.every_frames=600",
            "checkpoint.eval_episodes=1",
            f"hydra.run.dir={run}",
        ],
        tmp_path,
    )
    index = json.loads((run / "index.json").read_text())
    assert [e["frames"] for e in index] == [600, 1200]
    from torchrl_dadp.data import load_offline_dataset
    from torchrl_dadp.data.generation.locomotion import load_actor_checkpoint

    actor, meta = load_actor_checkpoint(run / index[-1]["path"])
    assert meta["env_name"] == "Hopper-v5" and meta["observation_dim"] == 11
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


def test_train_dynamics(tmp_path):
    run = tmp_path / "dyn"
    out = _run(
        [
            str(ROOT / "examples" / "dynamics" / "train_dynamics.py"),
            "data.steps=3000",
            "optim.steps=50",
            "threads=1",
            f"data.cache={tmp_path / 'cache'}",
            f"hydra.run.dir={run}",
        ],
        tmp_path,
    )
    assert "| forward |" in out and "| inverse |" in out
    assert (run / "forward.pt").exists() and (run / "inverse.pt").exists()


if __name__ == "__main__":
    pytest.main([__file__, "--capture", "no", "--exitfirst"] + sys.argv[1:])


@pytest.mark.parametrize("task", ["smoke", "smoke-hopper"])
def test_dadp_pipeline_stages_and_skip(tmp_path, task):
    run = tmp_path / "run"
    args = [
        str(ROOT / "examples" / "dadp" / "dadp.py"),
        f"task={task}",
        "threads=1",
        f"data.cache={tmp_path / 'cache'}",
        f"hydra.run.dir={run}",
    ]
    out = _run(args, tmp_path)
    for variant in ("diffuser", "dadp-f", "dadp-i"):
        assert f"| {variant} |" in out
    stages = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert stages == (
        ["diffusion.pt", "forward.pt", "inverse.pt", "return.pt"]
        if task == "smoke-hopper"
        else ["diffusion.pt", "forward.pt", "inverse.pt"]
    )
    assert (run / "results.md").exists() and (run / "e_eval.png").exists()
    mtimes = {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").iterdir()}
    _run(args, tmp_path)  # every stage's checkpoint exists: nothing is retrained
    assert {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").iterdir()} == mtimes
