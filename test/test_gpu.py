"""The device option on a CUDA device (marked ``gpu``; skipped without one, run by the device tool).

    python -m pytest test/test_gpu.py -m gpu -q

Each test checks a CUDA path against the CPU result of the same computation.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_dadp.envs import make_maze2d_env
from torchrl_dadp.modules import (
    DADPPlanner,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_planner,
)

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device"),
]


def _model():
    torch.manual_seed(0)
    return TrajectoryDiffusion(
        TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4
    )


def test_planner_on_cuda_in_a_cpu_env():
    """The simulator stays on the CPU; observations go to the planner's device and actions back."""
    planner = DADPPlanner(
        _model(), horizon=8, replan_every=4, action_mode="follow", goal_key="desired_goal"
    ).to("cuda")
    env = make_maze2d_env("umaze", seed=0, max_episode_steps=12)
    env.append_transform(planner.make_tensordict_primer())
    rollout = env.rollout(12, policy=planner)
    env.close()
    assert rollout.device == torch.device("cpu") and rollout["action"].device.type == "cpu"
    assert rollout["planner", "step"].reshape(-1).tolist() == [0, 1, 2, 3] * 3


def test_alignment_options_run_on_cuda():
    """Every feasibility object and the inverse rule follow the planner to the GPU, and the plans
    match the CPU's (same noise from a deterministic generator)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_dadp.modules import ForwardDynamicsVAE, InverseDynamicsVAE, PlannerSpec

    torch.manual_seed(0)
    vaes = {
        "forward": ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4),
        "inverse": InverseDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4),
    }
    spec = PlannerSpec(
        horizon=8,
        rollout="track",
        projection_steps=3,
        final_step="clipped",
        schedule="gated",
        gate_steps=1,
        n_guide_steps=2,
        action_mode="inverse",
        num_candidates=1,
    )
    td = TensorDict({"observation": torch.randn(3, 4)}, [3])
    actions = {}
    for device in ("cpu", "cuda"):
        planner = make_planner(spec, "dadp-f", _model(), {}, vaes=vaes).to(device)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            actions[device] = planner(td.clone())["action"]
    torch.testing.assert_close(actions["cuda"], actions["cpu"], atol=1e-4, rtol=1e-4)


def test_deterministic_plans_repeat_on_cuda():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    planner = DADPPlanner(_model(), horizon=8, num_candidates=1).to("cuda")
    td = TensorDict({"observation": torch.randn(3, 4)}, [3])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = planner(td.clone())["action"]
        b = planner(td.clone())["action"]
    assert a.device.type == "cpu"  # back on the input's device
    assert torch.equal(a, b) and torch.isfinite(a).all()


def _app(tmp_path, script, *overrides) -> str:
    """Run an example app on CUDA in ``tmp_path``; its stdout (it must succeed)."""
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / script),
            "device=cuda",
            *overrides,
            f"data.cache={tmp_path / 'cache'}",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=tmp_path,
        env={**os.environ, "MPLBACKEND": "Agg"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


def test_app_smoke_on_cuda_and_load_planner(tmp_path):
    from torchrl_dadp import load_planner

    assert "| dadp-f |" in _app(tmp_path, "dadp/dadp.py", "preset=smoke")
    planner = load_planner(tmp_path / "run", "dadp-f", device="cuda")
    assert next(planner.parameters()).device.type == "cuda"
    assert planner.guide.forward_energy is not None


def test_baseline_trains_on_cuda(tmp_path):
    out = _app(
        tmp_path,
        "baselines/offline.py",
        "algo=td3bc",
        "data.steps=5000",
        "optim.steps=20",
        "eval.episodes=1",
        "env.max_episode_steps=10",
    )
    assert "| td3bc |" in out
