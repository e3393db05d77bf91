"""Pretrained planner bundles: export, storage precision, loading, and the errors of a mismatch."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_dadp import load_planner, pretrained
from torchrl_dadp.checkpoints import (
    CheckpointError,
    save_diffusion_checkpoint,
    save_dynamics_checkpoint,
    save_planner_spec,
    save_return_checkpoint,
)
from torchrl_dadp.data import GaussianNormalizer
from torchrl_dadp.modules import (
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
)
from torchrl_dadp.modules.planner import PlannerSpec
from torchrl_dadp.pretrained import (
    available_pretrained,
    dequantize,
    evaluate_pretrained,
    export_pretrained,
    quantize_int8,
    read_pretrained,
)

OBS, ACT, H = 4, 2, 8


def _run_folder(root):
    """A DADP run's ``checkpoints/`` as the app writes it (untrained weights: this is about storage)."""
    torch.manual_seed(0)
    ckpt = root / "checkpoints"
    layout = TransitionLayout(OBS, ACT)
    model = TrajectoryDiffusion(
        TemporalUnet(layout.transition_dim, dim=16, dim_mults=(1, 2)),
        layout,
        num_steps=5,
        prediction_type="sample",
    )
    params = dict(model.named_parameters())
    ema = {
        k: v + 0.01 * torch.randn_like(v) if k in params else v
        for k, v in model.state_dict().items()
    }
    norms = {
        "observation": GaussianNormalizer.fit(torch.randn(200, OBS) * 3 + 1),
        "action": GaussianNormalizer.fit(torch.randn(200, ACT) * 0.5),
    }
    save_diffusion_checkpoint(ckpt / "diffusion.pt", model, ema_state=ema, normalization=norms)
    J = ReturnPredictor(layout.transition_dim, H, dim=8, dim_mults=(1, 4))
    save_return_checkpoint(
        ckpt / "return.pt", J, target_loc=1.0, target_scale=2.0, normalization=norms
    )
    for cls in (ForwardDynamicsVAE, InverseDynamicsVAE):
        save_dynamics_checkpoint(
            ckpt / f"{cls.kind}.pt", cls(OBS, ACT, hidden_dim=32, latent_dim=4)
        )
    spec = PlannerSpec(horizon=H, num_candidates=3, replan_every=1, beta=0.5)
    save_planner_spec(ckpt / "planner.json", spec, training_horizon=H, variants=["dadp-f"])
    save_planner_spec(
        ckpt / "planner_fast.json",
        spec.replace(sampler="ddim", num_sample_steps=2),
        training_horizon=H,
    )
    # the app's results.json (what the card records): a 20-step U-Maze evaluation, obs (x, y, vx, vy)
    record = {
        "task": "maze2d-umaze",
        "preset": "smoke",
        "score_name": "maze2d-umaze-pointmaze",
        "variants": {
            "dadp-f": {"episodes": 2, "score_mean": 1.5, "score_se": 0.5, "scores": [1, 2]}
        },
        "config": {
            "env": {
                "kind": "maze2d",
                "name": "umaze",
                "multi_goal": False,
                "max_episode_steps": 20,
            },
            "data": {"level": "medium"},
            "eval": {"seed": 3, "episodes": 2},
            "threads": 1,
        },
    }
    (root / "results.json").write_text(json.dumps(record))
    return root


def _actions(planner, seed=0):
    g = torch.Generator().manual_seed(seed)
    td = TensorDict(
        {
            "observation": torch.randn(5, OBS, generator=g),
            "is_init": torch.ones(5, 1, dtype=torch.bool),
        },
        [5],
    )
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        return planner(td)["action"]


@pytest.fixture
def run(tmp_path):
    return _run_folder(tmp_path / "run")


def test_float32_bundle_plans_exactly_as_the_run_folder(run, tmp_path):
    path = export_pretrained(run, tmp_path / "b.pt", dtype="float32", card={"data": "toy"})
    for variant in ("diffuser", "dadp-f", "dadp-i"):
        assert torch.equal(
            _actions(load_planner(path, variant)), _actions(load_planner(run, variant))
        )
    fast = load_planner(path, "dadp-f", tag="fast")
    assert fast.proposal.sample_kwargs["sampler"] == "ddim"
    assert fast.proposal.sample_kwargs["num_sample_steps"] == 2
    bundle = read_pretrained(path)
    assert bundle.card["data"] == "toy" and sorted(bundle.planners) == ["", "fast"]
    assert bundle.code_version == __import__("torchrl_dadp").__version__
    assert set(bundle.architecture) == {"diffusion", "return", "forward", "inverse"}
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "b.pt",
        "b.pt.sha256",
        "run",
    ]  # no temporary left


def test_half_precision_bundle_holds_the_ema_weights_rounded(run, tmp_path):
    from torchrl_dadp.checkpoints import load_diffusion_checkpoint

    path = export_pretrained(run, tmp_path / "b16.pt")
    full = export_pretrained(run, tmp_path / "b32.pt", dtype="float32")
    assert path.stat().st_size < 0.6 * full.stat().st_size
    ema, norms, _ = load_diffusion_checkpoint(run / "checkpoints" / "diffusion.pt")
    model, norms16, _, _ = read_pretrained(path).build_components()
    for key, value in ema.state_dict().items():
        assert torch.equal(model.state_dict()[key], value.half().float()), key
    # the normalizers are kept in float32
    assert torch.equal(norms16["observation"].loc, norms["observation"].loc)
    a16, a32 = _actions(load_planner(path, "dadp-f")), _actions(load_planner(run, "dadp-f"))
    assert (a16 - a32).abs().max() < 0.05 and not torch.equal(a16, a32)


def test_int8_storage_is_within_half_a_step_per_channel(run, tmp_path):
    w = torch.randn(16, 8, 5) * torch.linspace(0.1, 4, 16)[:, None, None]
    q = quantize_int8(w)
    err = (dequantize(q) - w).abs().amax(dim=(1, 2))
    assert (err <= q["scale"].flatten() / 2 + 1e-7).all()
    assert torch.equal(q["int8"].abs().amax(dim=(1, 2)), torch.full((16,), 127, dtype=torch.int8))
    small = export_pretrained(run, tmp_path / "q.pt", int8=["diffusion", "return"])
    half = export_pretrained(run, tmp_path / "h.pt")
    assert small.stat().st_size < 0.75 * half.stat().st_size
    assert read_pretrained(small).storage == {"dtype": "float16", "int8": ["diffusion", "return"]}
    load_planner(small, "dadp-f")  # rebuilds
    with pytest.raises(ValueError, match=r"int8=\['vae'\]: expected names from"):
        export_pretrained(run, tmp_path / "x.pt", int8=["vae"])


def test_a_bundle_the_code_builds_differently_is_one_clear_error(run, tmp_path):
    path = export_pretrained(run, tmp_path / "b.pt")
    raw = torch.load(path, weights_only=True)
    # a later code version whose U-Net has another width: the recorded shapes differ
    raw["components"]["diffusion"]["hparams"]["denoiser"]["dim"] = 8
    raw["code_version"] = "0.0.9"
    _save_bundle(raw, tmp_path / "changed.pt")
    with pytest.raises(
        CheckpointError, match=r"made with torchrl_dadp 0\.0\.9 .* builds it differently"
    ):
        load_planner(tmp_path / "changed.pt", "dadp-f")
    # a constructor argument this code does not know
    raw = torch.load(path, weights_only=True)
    raw["components"]["forward"]["hparams"]["num_flows"] = 2
    _save_bundle(raw, tmp_path / "unknown.pt")
    with pytest.raises(CheckpointError, match=r"builds it differently: TypeError"):
        load_planner(tmp_path / "unknown.pt", "dadp-f")
    raw["format_version"] = 99
    _save_bundle(raw, tmp_path / "newer.pt")
    with pytest.raises(CheckpointError, match="bundle format 99 .* is newer than"):
        load_planner(tmp_path / "newer.pt")
    with pytest.raises(CheckpointError, match="not a pretrained planner bundle"):
        load_planner(run / "checkpoints" / "diffusion.pt")
    with pytest.raises(
        FileNotFoundError, match=r"'pretrained:nowhere': no pretrained planner .* available"
    ):
        load_planner("pretrained:nowhere")
    with pytest.raises(KeyError, match="no planner settings tagged 'slow'"):
        load_planner(path, tag="slow")
    with pytest.raises(ValueError, match="holds the EMA weights only"):
        load_planner(path, use_ema=False)
    assert isinstance(available_pretrained(), list)


def test_the_card_records_the_threads_the_app_chose_for_threads_null(run, tmp_path):
    """A run at ``threads=null`` (the app's own count, runtime.job_threads) records the count it
    ran with in results.json's machine record: the card's evaluation threads are that number, the
    one ``evaluate --threads`` must repeat, not null."""
    record = json.loads((run / "results.json").read_text())
    record["config"]["threads"] = None
    record["machine"] = {"threads": 2}
    (run / "results.json").write_text(json.dumps(record))
    card = read_pretrained(export_pretrained(run, tmp_path / "b.pt")).card
    assert card["results"][""]["eval"] == {"seed": 3, "episodes": 2, "threads": 2}


def test_the_card_records_the_task_and_scores_and_evaluation_repeats_them(run, tmp_path, capsys):
    from torchrl_dadp.pretrained.cli import main

    extra = tmp_path / "card.json"
    extra.write_text(json.dumps({"data": "generated U-Maze"}))
    path = tmp_path / "b.pt"
    assert main(["export", str(run), str(path), "--dtype", "float32", "--card", str(extra)]) == 0
    assert "MB" in capsys.readouterr().out
    card = read_pretrained(path).card
    assert card["task"] == {
        "kind": "maze2d",
        "name": "umaze",
        "multi_goal": False,
        "level": "medium",
        "max_episode_steps": 20,
        "observation_key": "observation",
        "goal_key": None,
    }
    assert card["data"] == "generated U-Maze" and card["task_name"] == "maze2d-umaze"
    assert card["results"][""]["eval"] == {"seed": 3, "episodes": 2, "threads": 1}
    assert card["results"][""]["dadp-f"]["scores"] == [1, 2]
    # the card's episodes by default; the app's common random numbers make it repeatable
    first = evaluate_pretrained(path, "dadp-f")
    assert first["episodes"] == 2 and first["episode_length_mean"] == 20
    assert evaluate_pretrained(path, "dadp-f")["scores"] == first["scores"]
    assert evaluate_pretrained(path, "dadp-f", episodes=1, seed=4)["episodes"] == 1
    assert (
        main(["evaluate", str(path), "--variants", "dadp-f", "--json", str(tmp_path / "s.json")])
        == 0
    )
    out, err = capsys.readouterr()
    # not a shipped bundle: no shipped re-score to compare with; the training run's beside it
    row = f"| dadp-f | {first['score_mean']:.1f} ± {first['score_se']:.1f} | 2 | — | 1.5 ± 0.5 |"
    assert row in out
    assert "dadp-f: scoring" in err and "episodes" in err  # what it does, and the bar, on stderr
    record = json.loads((tmp_path / "s.json").read_text())
    assert record["variants"]["dadp-f"]["scores"] == first["scores"]
    assert (record["tag"], record["seed"], record["threads"]) == ("", 3, torch.get_num_threads())
    assert record["variants"]["dadp-f"]["wall_clock_s"] > 0
    # the command line (python -m: the module is __main__ there), as sota-check/pretrained.sh runs it
    cli = subprocess.run(
        [
            sys.executable,
            "-m",
            "torchrl_dadp.pretrained",
            "evaluate",
            str(path),
            "--variants",
            "dadp-f",
            "--threads",
            "1",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert cli.returncode == 0, cli.stderr
    assert "RuntimeWarning" not in cli.stderr, cli.stderr  # the package's __main__, run once
    assert f"| dadp-f | {first['score_mean']:.1f} ± {first['score_se']:.1f} | 2 |" in cli.stdout
    assert main(["evaluate", "pretrained:nowhere"]) == 2
    assert "no pretrained planner of that name" in capsys.readouterr().err


# ---------------------------------------------------------------------------
# The bundles that ship with the package

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
SHIPPED = ["hopper-medium", "maze2d-umaze", "maze2d-umaze-32k"]


def _card_block(name):
    import re

    text = (ROOT / "docs" / "pretrained" / f"{name}.md").read_text()
    return json.loads(re.search(r"```json\n(.*?)```", text, re.S).group(1))


def test_every_shipped_bundle_is_listed_here():
    assert available_pretrained() == sorted(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_bundle_plans_in_a_fresh_env_and_matches_its_card(name):
    from torchrl_dadp.envs import EvalTask
    from torchrl_dadp.pretrained import PRETRAINED_DIR, card_summary

    assert (PRETRAINED_DIR / f"{name}.pt").stat().st_size <= 10_000_000
    summary = card_summary(f"pretrained:{name}")
    assert _card_block(name) == json.loads(json.dumps(summary)), f"docs/pretrained/{name}.md"
    task = EvalTask(**summary["task"])
    for variant in summary["scores"]:
        env = task.make_env(0)
        planner = load_planner(f"pretrained:{name}", variant, action_spec=env.action_spec)
        env.append_transform(planner.make_tensordict_primer())
        rollout = env.rollout(5, policy=planner, break_when_any_done=False)
        assert rollout["action"].isfinite().all() and rollout["action"].abs().max() <= 1, variant
        every = summary["planner"]["replan_every"]  # the card's replanning (1: every step)
        assert rollout["planner", "step"].reshape(-1).tolist() == [t % every for t in range(5)]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_bundle_ships_its_own_rescore_of_the_card_episodes(name):
    """``<name>.scores.json``: ``evaluate --json`` of the shipped bundle itself on the card's
    episodes, at the card's thread count, every variant the run evaluated."""
    from torchrl_dadp.pretrained import card_summary, shipped_scores

    summary = card_summary(f"pretrained:{name}")
    shipped = shipped_scores(name)
    assert (shipped["tag"], shipped["seed"], shipped["threads"]) == (
        "",
        summary["eval"]["seed"],
        summary["eval"]["threads"],
    )
    assert sorted(shipped["variants"]) == sorted(summary["scores"])
    for variant, entry in shipped["variants"].items():
        assert entry["episodes"] == summary["eval"]["episodes"] == len(entry["scores"]), variant
        assert entry["wall_clock_s"] > 0


def test_pretrained_list_and_help_show_every_bundle_and_option(capsys):
    from torchrl_dadp.pretrained import shipped_scores
    from torchrl_dadp.pretrained.cli import _parser, main

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in SHIPPED:
        shipped = shipped_scores(name)["variants"]["dadp-f"]
        row = next(line for line in out.splitlines() if f"pretrained:{name} " in line)
        assert f"| {shipped['score_mean']:.1f} ± {shipped['score_se']:.1f} |" in row, row
        assert f"docs/pretrained/{name}.md" in row
    parser = _parser()
    commands = parser._subparsers._group_actions[0].choices
    assert sorted(commands) == ["evaluate", "export", "list"]
    for command, sub in commands.items():
        for action in sub._actions:
            assert action.help, (command, action.dest)  # every option says what it does
    with pytest.raises(SystemExit) as exit_:
        main(["evaluate", "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for option in ("--variants", "--episodes", "--seed", "--tag", "--threads", "--json"):
        assert option in text
    for name in SHIPPED:  # the measured time of each shipped bundle's re-score
        count = len(shipped_scores(name)["variants"])
        assert f"pretrained:{name}: {count} variants x" in text and "(measured)" in text


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_bundle_rescored_matches_its_shipped_scores(name):
    """The card's DADP-F episodes re-scored with the shipped (reduced-precision) weights give the
    shipped re-score's digits, within two standard errors of the card's full-precision score. All
    of the card's episodes: a batch of fewer draws other sampling noise, and one Hopper fall (a
    5-point episode, measured with three) puts a three-episode mean outside any normal interval."""
    from torchrl_dadp.pretrained import card_summary, shipped_scores

    summary = card_summary(f"pretrained:{name}")
    threads = torch.get_num_threads()
    torch.set_num_threads(summary["eval"]["threads"])
    try:
        ref = summary["scores"]["dadp-f"]
        got = evaluate_pretrained(f"pretrained:{name}", "dadp-f")
    finally:
        torch.set_num_threads(threads)
    shipped = shipped_scores(name)["variants"]["dadp-f"]
    assert got["episodes"] == ref["episodes"]
    for key in ("score_mean", "score_se"):
        assert f"{got[key]:.1f}" == f"{shipped[key]:.1f}", (key, got["scores"], shipped["scores"])
    assert abs(got["score_mean"] - ref["score_mean"]) <= 2 * ref["score_se"], (got["scores"], ref)


def _save_bundle(raw, path):
    """A bundle written by hand, with the SHA-256 beside it that read_pretrained checks."""
    torch.save(raw, path)
    pretrained.write_bundle_digest(path)
