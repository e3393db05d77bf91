"""Bad input at the surfaces users touch first: the example apps, tasks, cached datasets.

(The data layer's, checkpoints', models' and planner's own bad-input classes are tested beside
them: test_bad_input, test_models, test_guidance, test_planner.)
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import example_config, example_utils

from torchrl_dadp.data import DatasetError
from torchrl_dadp.data.generate import cached_dataset
from torchrl_dadp.envs import EvalTask

ROOT = Path(__file__).resolve().parents[1]


def _fails(args, cwd):
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 2, out.stdout[-2000:] + out.stderr[-2000:]
    errors = [line for line in out.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in out.stderr, out.stderr[-2000:]
    return errors[0]


def _dadp_config(*overrides):
    """The DADP app's composed config on the smoke preset."""
    return example_config(
        "dadp", ["preset=smoke", "data.horizon=16", "diffusion.dim_mults=[1,2,4,8]", *overrides]
    )


@pytest.mark.parametrize(
    "override,expected",
    [
        ("planner.action_mode=teleport", "planner.action_mode='teleport': expected one of"),
        ("guidance.energy_dtype=int8", "guidance.energy_dtype='int8': expected one of"),
        ("eval.variants=[diffuser,dadp-x]", "eval.variants: unknown ['dadp-x']"),
        ("guidance.beta=-0.5", "guidance.beta=-0.5: expected a finite non-negative number"),
        ("guidance.alpha=nan", "guidance.alpha=nan: expected a finite non-negative number"),
        ("data.horizon=12", "data.horizon=12: expected a positive multiple of 8"),
        ("diffusion.batch_size=0", "diffusion.batch_size=0: expected a positive integer"),
        ("dynamics.steps=-1", "dynamics.steps=-1: expected a positive integer"),
        ("logger.backend=mlflowx", "mlflowx"),
        (
            "diffusion.snapshots=[2,9]",
            "diffusion.snapshots=[2, 9]: expected distinct update counts from 1 to "
            "diffusion.steps=5",
        ),
        ("diffusion.snapshots=[2,2]", "diffusion.snapshots=[2, 2]: expected distinct"),
        ("planner.goal_hold=0", "planner.goal_hold=0: expected a positive number, or None"),
        ("guidance.beta_inverse=-1", "guidance.beta_inverse=-1: expected a finite non-negative"),
        ("guidance.beta_forward=nan", "guidance.beta_forward=nan: expected a finite non-negative"),
        ("eval.episodes=0", "eval.episodes=0: expected an integer >= 1"),
        ("eval.episodes=-3", "eval.episodes=-3: expected an integer >= 1"),
        ("planner.num_candidates=0", "planner.num_candidates=0: expected an integer >= 1"),
        ("planner.replan_every=0", "planner.replan_every=0: expected an integer >= 1, or None"),
        ("threads=0", "threads=0: expected an integer >= 1"),
        ("logger.exp_name=../../x", "logger.exp_name='../../x'"),
        ("planner.goal_speed=-0.1", "planner.goal_speed=-0.1: expected a positive number"),
        (
            "planner.goal_arrival=0 planner.warm_start=3",
            "planner.goal_arrival=0: expected a positive number",
        ),
        (
            "diffusion.first_transition_weight=-2",
            "diffusion.first_transition_weight=-2: expected a finite non-negative number",
        ),
        (
            "diffusion.start_relative=true diffusion.prediction_type=epsilon",
            "diffusion.start_relative=true needs diffusion.prediction_type=sample",
        ),
    ],
)
def test_dadp_app_rejects_bad_settings_before_training(override, expected):
    """The app's first call (``check_config``), in process on the composed config."""
    utils = example_utils("dadp")
    utils.check_config(_dadp_config())  # the defaults pass
    with pytest.raises(ValueError) as err:
        utils.check_config(_dadp_config(*override.split()))
    assert expected in str(err.value)


def test_dadp_app_bad_input_ends_in_one_line_and_writes_nothing(tmp_path):
    """The app's exit path, once as a process: one ``error:`` line, exit status 2, no traceback,
    nothing trained or cached."""
    run = tmp_path / "run"
    message = _fails(
        [
            str(ROOT / "examples" / "dadp" / "dadp.py"),
            "preset=smoke",
            "data.source=/nonexistent/hopper.hdf5",
            f"data.cache={tmp_path / 'cache'}",
            f"hydra.run.dir={run}",
        ],
        tmp_path,
    )
    assert "data.source='/nonexistent/hopper.hdf5'" in message
    assert written(run) == [] and not (tmp_path / "cache").exists()


def written(run):
    """What a run wrote into its folder, beside Hydra's own record (``.hydra/``, the log) and the
    run lock."""
    ignored = {".hydra", ".run.lock", "dadp.log", "offline.log", "train_dynamics.log"}
    return sorted(p.name for p in run.iterdir() if p.name not in ignored) if run.exists() else []


@pytest.mark.parametrize(
    "app, override, expected",
    [
        ("baselines", "optim.lr=0", "optim.lr=0: expected a positive number"),
        ("baselines", "optim.steps=-5", "optim.steps=-5: expected an integer >= 1"),
        ("baselines", "algo=mppi algo.top_k=0", "algo.top_k=0: expected an integer >= 1"),
        (
            "baselines",
            "algo=iql algo.expectile=1.0",
            "algo.expectile=1.0: expected a number in (0, 1)",
        ),
        ("baselines", "logger.exp_name=a/b", "logger.exp_name='a/b': expected a plain name"),
        ("baselines", "logger.backend=nope", "nope"),
        ("baselines", "eval.seed=-1", "eval.seed=-1: expected an integer >= 0"),
        ("baselines", "env.name=tiny", "unknown maze 'tiny'"),
        ("baselines", "data.source=missing.hdf5", "data.source='missing.hdf5'"),
        ("baselines", "algo=cem task=hopper-medium", "algo=cem needs a known reward model"),
        ("baselines", "algo=fql algo.q_aggregation=max", "algo.q_aggregation='max': expected"),
        ("baselines", "algo=fql algo.flow_steps=0", "algo.flow_steps=0: expected an integer"),
        ("baselines", "algo=diffusion_bc algo.num_steps=0", "algo.num_steps=0: expected an"),
        ("dynamics", "logger.backend=nope", "nope"),
        (
            "dynamics",
            "data.test_fraction=1.0",
            "data.test_fraction=1.0: expected a number in (0, 1)",
        ),
        ("dynamics", "data.task=maze2d", "data.task='maze2d': expected maze2d-"),
        ("dynamics", "data.normalizer=minmax", "data.normalizer='minmax': expected one of"),
        ("dynamics", "optim.batch_size=0", "optim.batch_size=0: expected an integer >= 1"),
        ("dadp", "data.source=missing.hdf5", "data.source='missing.hdf5'"),
        ("dadp", "seed=1.5", "seed=1.5: expected an integer >= 0"),
    ],
)
def test_every_app_checks_its_whole_config_first(app, override, expected):
    """Each app's ``check_config`` (its first call) on the composed config: the defaults pass,
    each bad key fails naming it."""
    utils = example_utils(app)
    base = (
        ["preset=smoke", "data.horizon=16", "diffusion.dim_mults=[1,2,4,8]"]
        if app == "dadp"
        else []
    )
    utils.check_config(example_config(app, base))
    with pytest.raises((ValueError, FileNotFoundError)) as err:
        utils.check_config(example_config(app, [*base, *override.split()]))
    assert expected in str(err.value)


def test_a_named_planner_is_a_plain_name():
    """It names files (``plans_<name>.png``) and logger folders: a path is refused."""
    from omegaconf import OmegaConf

    cfg = _dadp_config()
    OmegaConf.update(cfg, "planners", {"../x": {"variant": "dadp-f"}}, force_add=True)
    with pytest.raises(ValueError, match=r"named planner='\.\./x': expected a plain name"):
        example_utils("dadp").check_config(cfg)


def test_a_level_without_shipped_sac_actors_fails_naming_the_env(tmp_path):
    """A level whose behaviour policy is not shipped fails in the dataset step, naming the env."""
    with pytest.raises(
        (DatasetError, FileNotFoundError), match="no SAC actors shipped for 'Ant-v5'"
    ):
        cached_dataset(
            "locomotion", "Ant-v5", cache=tmp_path / "cache", steps=1000, seed=0, level="medium"
        )
    assert not list(tmp_path.rglob("*.hdf5"))  # nothing half-written


def test_baselines_app_multi2d_fails_in_one_line(tmp_path):
    message = _fails(
        [
            str(ROOT / "examples" / "baselines" / "offline.py"),
            "env.multi_goal=true",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        tmp_path,
    )
    assert "single-task" in message
    assert written(tmp_path / "run") == [] and not (tmp_path / "datasets").exists()


def test_eval_task_rejects_unknown_kind_maze_and_env():
    with pytest.raises(
        ValueError, match=r"env.kind='atari': expected one of \['maze2d', 'locomotion'"
    ):
        EvalTask("atari", "pong")
    with pytest.raises(ValueError, match="unknown maze 'tiny'"):
        EvalTask("maze2d", "tiny")
    with pytest.raises(ValueError, match="unknown locomotion env 'Hoppr-v5'"):
        EvalTask("locomotion", "Hoppr-v5").make_env()


def test_cached_dataset_errors_name_the_path(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    with pytest.raises(DatasetError, match="not_a_folder"):
        cached_dataset("maze2d", "umaze", cache=blocker / "datasets", steps=100)
    with pytest.raises(ValueError, match="the generator makes 'maze2d' or 'locomotion' data"):
        cached_dataset("atari", "pong", cache=tmp_path, steps=100)
    with pytest.raises(ValueError, match=r"unknown maze 'umazee'; expected one of \['large'"):
        cached_dataset("maze2d", "umazee", cache=tmp_path, steps=100)
    assert not list(tmp_path.rglob("*.hdf5"))


RACER = """
import sys, time
from pathlib import Path
from torchrl_dadp.data.generate import cached_dataset
folder, me = Path(sys.argv[1]), sys.argv[2]
(folder / f"ready{me}").touch()
while len(list(folder.glob("ready*"))) < 2:  # both imported: start together
    time.sleep(0.001)
print("path:", cached_dataset("maze2d", "umaze", cache=folder / "cache", steps=20_000))
"""


def test_two_processes_asking_for_one_uncached_dataset_both_get_it(tmp_path):
    # two seeds of one dataset side by side (sota-check's JOBS=2) on a fresh clone: both find no
    # file and start generating; the second used to fail with "... exists" after its whole rollout
    racers = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, str(tmp_path), str(i)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [r.communicate(timeout=300) for r in racers]
    for racer, (out, err) in zip(racers, outs):
        assert racer.returncode == 0, err
        assert (
            out.splitlines()[-1] == f"path: {tmp_path / 'cache' / 'maze2d-umaze-20000-seed0.hdf5'}"
        )
    assert [p.name for p in (tmp_path / "cache").glob("*.hdf5")] == [
        "maze2d-umaze-20000-seed0.hdf5"
    ]


def test_dadp_app_refuses_a_stage_trained_with_other_settings(tmp_path):
    # a finished stage is skipped: its checkpoint must match the config, or a changed
    # prediction type (or architecture) would be ignored silently
    from torchrl_dadp.checkpoints import save_diffusion_checkpoint
    from torchrl_dadp.modules import TransitionLayout

    utils = example_utils("dadp")
    overrides = ["preset=smoke", f"data.cache={tmp_path / 'cache'}"]
    cfg = example_config("dadp", [*overrides, "diffusion.prediction_type=epsilon"])
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    old = run / "checkpoints" / "diffusion.pt"
    save_diffusion_checkpoint(old, utils.make_diffusion(cfg, TransitionLayout(4, 2)))
    before = old.read_bytes()
    message = _fails(
        [str(ROOT / "examples" / "dadp" / "dadp.py"), *overrides, f"hydra.run.dir={run}"], tmp_path
    )
    assert f"{old} was trained with other settings" in message
    assert "prediction_type='epsilon' there, 'sample' in the config" in message
    assert "delete it" in message and old.read_bytes() == before  # left as it was
    # refused before any training: no other stage was trained
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["diffusion.pt"]


def test_check_reused_names_every_differing_setting():
    from torchrl_dadp.checkpoints import CheckpointError
    from torchrl_dadp.modules import ForwardDynamicsVAE, ReturnPredictor
    from torchrl_dadp.trainers import check_reused

    J = ReturnPredictor(6, 16, dim=8, dim_mults=(1, 4))
    check_reused("return.pt", J, ReturnPredictor(6, 16, dim=8, dim_mults=[1, 4]))  # lists = tuples
    other = ReturnPredictor(6, 32, dim=8, dim_mults=(1, 8))
    with pytest.raises(
        CheckpointError,
        match=r"dim_mults=\[1, 4\] there, \[1, 8\] in the config; horizon=16 there, 32",
    ):
        check_reused("return.pt", J, other)
    with pytest.raises(CheckpointError, match="latent_dim=32 there, 16 in the config"):
        check_reused(
            "forward.pt", ForwardDynamicsVAE(4, 2), ForwardDynamicsVAE(4, 2, latent_dim=16)
        )


def test_stages_trained_on_other_data_are_refused(tmp_path, monkeypatch):
    """A finished stage (or an interrupted one's trainer state) of an earlier file of the same name
    is not reused: its saved statistics or the state's data digest must match today's data."""
    import numpy as np

    from torchrl_dadp.checkpoints import (
        CheckpointError,
        save_dynamics_checkpoint,
        save_return_checkpoint,
    )
    from torchrl_dadp.data import load_offline_dataset
    from torchrl_dadp.objectives import ReturnLoss
    from torchrl_dadp.trainers.resume import _write_record

    utils = example_utils("dadp")
    cfg = _dadp_config("return_model.enabled=true")
    rng = np.random.default_rng(0)
    n = 400
    arrays = {
        "observations": rng.normal(size=(n, 4)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": (np.arange(n) % 100 == 99),
    }

    def load(a):
        rb = load_offline_dataset(a, horizon=16, discount=cfg.return_model.discount)
        return rb, utils.make_normalization(cfg, rb.transitions)

    rb, norms = load(arrays)
    layout = utils.make_layout(rb.transitions)
    monkeypatch.chdir(tmp_path)  # the app's stages live in the run folder's checkpoints/
    ckpt = Path("checkpoints")
    ckpt.mkdir()
    save_dynamics_checkpoint(
        ckpt / "forward.pt", utils.make_vae(cfg, "forward", layout), normalization=norms
    )
    loc, scale = ReturnLoss.fit_target(rb.transitions["return_to_go"])
    J = utils.make_return_predictor(cfg, layout)
    save_return_checkpoint(ckpt / "return.pt", J, target_loc=loc, target_scale=scale)
    state = ckpt / "diffusion_trainer"
    state.mkdir()
    settings = utils.stage_settings(cfg, "diffusion", rb.digest())
    _write_record(state, {"config": settings}, {})
    utils.check_finished_stages(cfg, layout, *load(dict(arrays)))  # same data: reused

    other = {**arrays, "observations": arrays["observations"] + 0.5}  # other states
    with pytest.raises(CheckpointError) as err:
        utils.check_finished_stages(cfg, layout, *load(other))
    assert f"{ckpt / 'forward.pt'} was trained on other data than" in str(err.value)
    assert "observation normalizer (limits) loc[0]" in str(err.value) and "delete it" in str(
        err.value
    )

    (ckpt / "forward.pt").unlink()
    other = {**arrays, "rewards": arrays["rewards"] * 2}  # same states and actions: J's target
    with pytest.raises(CheckpointError, match=r"return\.pt was trained on other data .*J's return"):
        utils.check_finished_stages(cfg, layout, *load(other))

    (ckpt / "return.pt").unlink()
    with pytest.raises(
        CheckpointError,
        match=r"diffusion_trainer holds trainer state saved with "
        r"other settings \(config\.data\.digest=",
    ):
        utils.check_finished_stages(cfg, layout, *load(other))


def test_leftover_trainer_state_is_checked_before_any_training(tmp_path):
    """An interrupted stage's trainer state from other settings: one error line naming the folder
    and the differing settings, before any stage trains; state without a record is refused too."""
    from torchrl_dadp.trainers.resume import _write_record

    utils = example_utils("dadp")
    overrides = ["preset=smoke", f"data.cache={tmp_path / 'cache'}"]
    cfg = example_config("dadp", [*overrides, "diffusion.dim=16"])
    run = tmp_path / "run"
    state = run / "checkpoints" / "diffusion_trainer"
    state.mkdir(parents=True)
    _write_record(state, {"config": utils.stage_settings(cfg, "diffusion", "0" * 64)}, {})
    app = [str(ROOT / "examples" / "dadp" / "dadp.py"), *overrides, f"hydra.run.dir={run}"]
    message = _fails(app, tmp_path)
    assert f"{state} holds trainer state saved with other settings" in message
    assert "config.dim=16 there, 8 now" in message and "delete it" in message
    assert f"config.data.digest='{'0' * 64}' there" in message  # and the data it was trained on
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
        "diffusion_trainer",
        "diffusion_trainer.settings.json",
    ]  # nothing was trained
    (run / "checkpoints" / "diffusion_trainer.settings.json").unlink()
    message = _fails(app, tmp_path)
    assert "trainer state without a readable record of its settings" in message


def test_a_finished_baseline_run_cannot_break_the_next(tmp_path):
    args = [
        str(ROOT / "examples" / "baselines" / "offline.py"),
        "algo=iql",
        "threads=1",
        "data.steps=5000",
        f"data.cache={tmp_path / 'cache'}",
        "optim.steps=10",
        "optim.batch_size=32",
        "eval.episodes=1",
        "env.max_episode_steps=10",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}

    def ok(extra):
        out = subprocess.run(
            [sys.executable, *args, *extra], cwd=tmp_path, env=env, capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr[-2000:]
        return out.stdout

    ok([])
    # a quick trial with smaller networks left its finished state: the next run says so
    message = _fails([*args, "network.hidden=64"], tmp_path)
    assert (
        f"{tmp_path / 'run' / 'iql_trainer'} holds trainer state saved with other settings"
        in message
    )
    assert "config.network.hidden=256 there, 64 now" in message
    # the same settings again: the finished state is reused (evaluation only); more steps resume it
    assert "| iql |" in ok([])
    assert "| iql |" in ok(["optim.steps=12"])
    # the cached file replaced by other data of the same name (other actors, say): refused
    (cached,) = (tmp_path / "cache").glob("*.hdf5")
    other = cached_dataset("maze2d", "umaze", cache=tmp_path / "other", steps=5000, seed=1)
    os.replace(other, cached)
    message = _fails(args, tmp_path)
    assert (
        "iql_trainer holds trainer state saved with other settings (config.data.digest=" in message
    )


def test_a_relative_data_source_is_resolved_against_the_start_directory(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    message = _fails(
        [
            str(ROOT / "examples" / "dadp" / "dadp.py"),
            "preset=smoke",
            "data.source=missing/umaze.hdf5",
            f"hydra.run.dir={tmp_path / 'elsewhere' / 'run'}",
        ],
        tmp_path,
    )
    assert str(tmp_path.resolve() / "missing" / "umaze.hdf5") in message
