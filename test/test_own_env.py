"""A user's own env and data through the DADP app: a Gymnasium id the app has never seen
(``task=gym``) and a TorchRL env from a factory (``env.kind=custom``), each from the config alone
and a D4RL-format file of their own."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_dadp.data.formats import d4rl_arrays_from_transitions, write_d4rl_hdf5
from torchrl_dadp.envs import EvalTask, load_env_factory, make_gym_env, wrap_eval_env

ROOT = Path(__file__).resolve().parents[1]
APP = ROOT / "examples" / "dadp" / "dadp.py"

# a user's own module: a TorchRL env whose state entry is not called "observation"
FACTORY = """
from torchrl.envs import GymEnv, RenameTransform, TransformedEnv


def make_env():
    return TransformedEnv(GymEnv("Pendulum-v1"), RenameTransform(["observation"], ["state"]))
"""


@pytest.fixture(scope="module")
def pendulum_file(tmp_path_factory):
    """1 000 random-action Pendulum-v1 steps (episodes of 50) in D4RL's format."""
    torch.manual_seed(0)
    env = make_gym_env("Pendulum-v1", seed=0, max_episode_steps=50)
    rollout = env.rollout(1000, break_when_any_done=False)
    env.close()
    path = tmp_path_factory.mktemp("data") / "pendulum-random.hdf5"
    write_d4rl_hdf5(path, d4rl_arrays_from_transitions(rollout))
    return path


def _app(args, cwd, extra_path=None):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    if extra_path is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(extra_path), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, str(APP), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def _smoke(tmp_path, *overrides):
    task = [] if any(o.startswith("task=") for o in overrides) else ["task=gym"]
    return [
        *task,
        "preset=smoke",
        "threads=1",
        "eval.every=0",
        f"hydra.run.dir={tmp_path / 'run'}",
        *overrides,
    ]


def test_a_gymnasium_env_the_app_has_never_seen_runs_end_to_end(pendulum_file, tmp_path):
    out = _app(_smoke(tmp_path, "env.name=Pendulum-v1", f"data.source={pendulum_file}"), tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    for variant in ("diffuser", "dadp-f", "dadp-i"):
        assert f"| {variant} |" in out.stdout
    assert "score (return)" in out.stdout
    assert "has no simulator: plans are not replayed" in out.stdout
    # the run folder plans in a fresh env of its task, as load_planner rebuilds it
    from torchrl_dadp import load_planner

    env = EvalTask("gym", "Pendulum-v1", max_episode_steps=30).make_env(1)
    planner = load_planner(tmp_path / "run", "dadp-f", action_spec=env.action_spec)
    env.append_transform(planner.make_tensordict_primer())
    rollout = env.rollout(4, policy=planner)
    assert rollout["action"].abs().max() <= 2.0 and rollout["action"].isfinite().all()
    assert planner.layout.observation_dim == 3 and planner.layout.action_dim == 1


def test_an_own_torchrl_env_from_a_factory_with_its_own_keys(pendulum_file, tmp_path):
    (tmp_path / "my_envs.py").write_text(FACTORY)
    overrides = _smoke(
        tmp_path,
        "env.kind=custom",
        "env.name=my_envs:make_env",
        "env.observation_key=state",
        "env.max_episode_steps=30",
        "logger.exp_name=dadp_my_pendulum",
        f"data.source={pendulum_file}",
        "eval.variants=[diffuser,dadp-f]",
    )
    out = _app(overrides, tmp_path, extra_path=tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "| dadp-f |" in out.stdout


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["env.name=Pendulum-v1"], "data.source: env.kind=gym has no data generator"),
        (["env.name=Pendulm-v1", "data.source=x.hdf5"], "env.name='Pendulm-v1': not a registered"),
        (
            ["env.name=MountainCarContinuous-v0", "data.source={data}"],
            r"does not fit the env .*observation size 2",
        ),
        (
            ["env.name=Pendulum-v1", "data.source={data}", "env.observation_key=state"],
            r"no observation entry 'state'; it has \['observation'",
        ),
        (
            ["env.kind=custom", "env.name=my_envs:nothing", "data.source={data}"],
            "env factory 'my_envs:nothing': cannot import it",
        ),
        (
            ["env.name=Pendulum-v1", "data.source={data}", "env.goal_key=observation"],
            "diffusion.condition_on_goal=False with env.goal_key='observation'",
        ),
        (["task=maze2d-umaze", "env.name=umazee"], r"env.name='umazee': unknown maze 'umazee'"),
    ],
)
def test_a_bad_env_setting_is_one_line_before_training(pendulum_file, tmp_path, overrides, message):
    """Each names the key and what was expected, before any stage trains (no usage text of the
    data generator, no traceback)."""
    import re

    (tmp_path / "my_envs.py").write_text(FACTORY)
    overrides = [o.replace("{data}", str(pendulum_file)) for o in overrides]
    out = _app(_smoke(tmp_path, *overrides), tmp_path, extra_path=tmp_path)
    assert out.returncode == 2, out.stdout[-2000:] + out.stderr[-2000:]
    text = out.stdout + out.stderr
    assert re.search(message, text), text[-2000:]
    assert "usage:" not in text and "Traceback" not in text
    assert not (tmp_path / "run" / "checkpoints" / "forward.pt").exists()


def test_wrap_eval_env_renames_keys_and_adds_what_is_missing():
    from torchrl.envs import GymEnv, RenameTransform, StepCounter, TransformedEnv

    base = TransformedEnv(GymEnv("Pendulum-v1"), RenameTransform(["observation"], ["state"]))
    base.append_transform(StepCounter(max_steps=7))
    env = wrap_eval_env(base, observation_key="state", max_episode_steps=3)
    env.set_seed(0)
    rollout = env.rollout(20)
    # its own StepCounter (7) is kept, not doubled; the state is the planner's "observation"
    assert rollout.shape == (7,) and "state" not in rollout.keys()
    assert rollout["observation"].dtype == torch.float32
    assert rollout["next", "episode_reward"][-1].item() == pytest.approx(
        rollout["next", "reward"].sum().item(), rel=1e-5
    )
    with pytest.raises(ValueError, match="expected a dotted path"):
        load_env_factory("make_env")
    with pytest.raises(ValueError, match="'torchrl_dadp.envs:KINDS': tuple is not callable"):
        load_env_factory("torchrl_dadp.envs:KINDS")
