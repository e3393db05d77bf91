"""Hostile or damaged files are refused: no pickled code is loaded, names never become paths
outside their folder, malformed or altered bundles are one CheckpointError, writes are whole."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import loader_audit
import pytest
import torch
from conftest import example_utils

from torchrl_dadp import pretrained
from torchrl_dadp.checkpoints import CheckpointError, read_run_planner
from torchrl_dadp.files import atomic_path, check_file_name, sha256_of

ROOT = Path(__file__).resolve().parents[1]


def test_the_loader_audit_passes_over_the_whole_repository():
    """No call in the repository's Python (shell scripts' included) can run code from a file it
    reads, except at the allowed sites, each of which is still there (no stale allowance)."""
    unallowed, allowed = loader_audit.audit()
    assert not unallowed, "\n".join(map(str, unallowed))
    assert {(f.path, f.call) for f in allowed} == set(loader_audit.ALLOWED)
    sources = {path for path, _, _ in loader_audit.repository_sources()}
    assert {"setup.py", "docs/api/conf.py", "sota-check/common.sh"} <= sources
    guarded = (ROOT / "torchrl_dadp/trainers/trainer.py").read_text()
    check, load = "refuse_code_in_state(save_file)", "trainer.load_from_file(save_file)"
    assert check in guarded and load in guarded
    assert guarded.index(check) < guarded.index(load)  # the allowed load follows its guard


@pytest.mark.parametrize(
    "source, call",
    [
        ("import torch\ntorch.load(p)", "torch.load"),
        ("from torch import load\nload(p, weights_only=True)\nload(p)", "torch.load"),
        ("import torch as T\nT.load(p, weights_only=False)", "torch.load"),
        ("import torch\ntorch.serialization.load(p)", "torch.serialization.load"),
        ("import torch\ntorch.hub.load('a/b', 'm')", "torch.hub.load"),
        ("import pickle\npickle.loads(b)", "pickle"),
        ("from pickle import loads as l\nl(b)", "pickle"),
        ("import dill", "dill"),
        ("import joblib\njoblib.load(p)", "joblib"),
        ("import numpy as np\nnp.load(p, allow_pickle=True)", "numpy.load"),
        ("import yaml\nyaml.load(f)", "yaml.load"),
        ("import yaml\nyaml.load(f, Loader=yaml.Loader)", "yaml.Loader"),
        ("from yaml import unsafe_load\nunsafe_load(f)", "yaml.unsafe_load"),
        ("import yaml\nyaml.full_load(f)", "yaml.full_load"),
        ("from yaml import FullLoader, load\nload(f, FullLoader)", "yaml.load"),
        ("import tensordict\ntensordict.load(p)", "tensordict.load"),
        (
            "from tensordict import TensorDict\nTensorDict.load_memmap(p)",
            "tensordict.TensorDict.load_memmap",
        ),
        ("trainer.load_from_file(p)", "?.load_from_file"),
        ("buffer.loads(p)", "?.loads"),
        ("import importlib\nimportlib.import_module(card['module'])", "importlib.import_module"),
        ("from importlib import import_module as im\nim(name)", "importlib.import_module"),
        ("__import__(name)", "__import__"),
        ("exec(text)", "exec"),
        ("from hydra.utils import instantiate\ninstantiate(cfg)", "hydra.utils.instantiate"),
        ("import pydoc\npydoc.locate(name)", "pydoc.locate"),
    ],
)
def test_the_loader_audit_fails_on_each_planted_pattern(source, call):
    found = loader_audit.audit_source(source, "planted.py")
    assert any(f.call.startswith(call) for f in found), found


def test_the_loader_audit_reads_the_python_of_shell_scripts():
    script = textwrap.dedent(
        """\
        x=$(python -c "import pickle; pickle.loads(b'')")
        python3 - "$1" <<'EOF'
        import torch
        torch.load("a.pt")
        EOF
        """
    )
    code = loader_audit.shell_python(script)
    assert [line for line, _ in code] == [1, 3]
    found = [f for line, text in code for f in loader_audit.audit_source(text, "x.sh")]
    assert {f.call for f in found} == {"pickle", "pickle.loads", "torch.load"}
    safe = (
        "import torch\ntorch.load(p, weights_only=True)\nimport yaml\nyaml.load(f, yaml.SafeLoader)"
    )
    assert loader_audit.audit_source(safe, "safe.py") == []


@pytest.mark.parametrize("name", ["../maze2d-umaze", "a/b", "..", ".hidden", "", "x\\y", "~root"])
def test_names_that_become_paths_are_plain_names(name):
    with pytest.raises(ValueError, match="expected a plain name"):
        check_file_name(name, "eval.tag")


def test_a_pretrained_name_cannot_leave_the_assets_folder(tmp_path):
    outside = tmp_path / "evil.pt"
    outside.write_bytes(b"not read")
    relative = Path(shutil.os.path.relpath(outside, pretrained.PRETRAINED_DIR)).with_suffix("")
    with pytest.raises(ValueError, match=r"pretrained name=.*expected a plain name"):
        pretrained.read_pretrained(f"pretrained:{relative}")


def test_a_tag_cannot_leave_the_run_folder(tmp_path):
    (tmp_path / "planner.json").write_text("{}")
    with pytest.raises(ValueError, match=r"tag='\.\./planner': expected a plain name"):
        read_run_planner(tmp_path, tag="../planner")


def test_the_app_refuses_a_tag_that_is_a_path():
    from conftest import example_config

    utils = example_utils("dadp")
    cfg = example_config("dadp", ["eval.tag=../../elsewhere"])
    with pytest.raises(ValueError, match=r"eval.tag='\.\./\.\./elsewhere'"):
        utils.check_config(cfg)


def _bundle_entries():
    raw = torch.load(
        pretrained.PRETRAINED_DIR / "maze2d-umaze.pt", map_location="cpu", weights_only=True
    )
    return raw


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda raw: raw.pop("format_version"), r"malformed bundle, without \['format_version'\]"),
        (lambda raw: raw.pop("components"), r"without \['components'\]"),
        (lambda raw: raw.update(format_version="one"), r"format_version='one' \(expected an int\)"),
        (lambda raw: raw["components"].pop("diffusion"), r"no 'diffusion' among its components"),
        (
            lambda raw: raw["components"]["forward"].update(state=3),
            r"component 'forward' is not a checkpoint payload with a 'state' dict",
        ),
        (lambda raw: raw.update(format="something else"), "not a pretrained planner bundle"),
        (lambda raw: raw.update(planners=[1]), "planners is not a dict of planner settings"),
        (lambda raw: raw["planners"].update({"": 3}), "planners is not a dict of planner"),
        (lambda raw: raw.update(architecture={"diffusion": 3}), "architecture is not a dict"),
        (lambda raw: raw.update(card="hello"), "card is not a dict"),
        (lambda raw: raw.update(code_version=1), "code_version is not a version string"),
        (
            lambda raw: raw["components"]["forward"].update(normalizers=[1]),
            "component 'forward''s normalizers or hparams is not a dict",
        ),
        (lambda raw: raw["components"].update(extra={}), "component 'extra' is not one of"),
    ],
)
def test_every_malformed_bundle_is_one_checkpoint_error(tmp_path, damage, message):
    raw = _bundle_entries()
    damage(raw)
    path = tmp_path / "bundle.pt"
    _save_bundle(raw, path)
    with pytest.raises(CheckpointError, match=message) as err:
        pretrained.read_pretrained(path)
    assert str(path) in str(err.value)


def test_a_truncated_bundle_is_one_checkpoint_error(tmp_path):
    path = tmp_path / "bundle.pt"
    path.write_bytes((pretrained.PRETRAINED_DIR / "maze2d-umaze.pt").read_bytes()[:5000])
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        pretrained.read_pretrained(path)


def test_every_shipped_bundle_has_its_digest_recorded_and_matching():
    shipped = sorted(p.name for p in pretrained.PRETRAINED_DIR.glob("*.pt"))
    recorded = pretrained.recorded_digests()
    assert sorted(recorded) == shipped
    for name in shipped:
        assert recorded[name] == sha256_of(pretrained.PRETRAINED_DIR / name), name


def test_an_altered_shipped_bundle_is_refused(tmp_path, monkeypatch):
    """One flipped byte in a shipped bundle (a corrupted or replaced file) fails on load."""
    assets = tmp_path / "pretrained"
    assets.mkdir()
    shutil.copy(pretrained.PRETRAINED_DIR / "maze2d-umaze.pt", assets)
    shutil.copy(pretrained.DIGESTS_FILE, assets)
    monkeypatch.setattr(pretrained.digests, "PRETRAINED_DIR", assets)
    monkeypatch.setattr(pretrained.digests, "DIGESTS_FILE", assets / "SHA256SUMS")
    pretrained.read_pretrained("pretrained:maze2d-umaze")  # the recorded bytes load
    # by its path in the package too (what `evaluate` gets from pretrained.sh): SHA256SUMS, no
    # .sha256 beside it
    pretrained.read_pretrained(assets / "maze2d-umaze.pt")
    data = bytearray((assets / "maze2d-umaze.pt").read_bytes())
    data[len(data) // 2] ^= 0x01
    (assets / "maze2d-umaze.pt").write_bytes(bytes(data))
    for source in ("pretrained:maze2d-umaze", str(assets / "maze2d-umaze.pt")):
        with pytest.raises(
            CheckpointError, match="is not the .* recorded in .*corrupted or was replaced"
        ):
            pretrained.read_pretrained(source)
    (assets / "other.pt").write_bytes(bytes(data))  # shipped without a digest
    with pytest.raises(CheckpointError, match="without a recorded SHA-256"):
        pretrained.read_pretrained("pretrained:other")
    # recording a new bundle's digest (what export_pretrained does in the assets folder)
    digest = pretrained.record_digest(assets / "other.pt")
    assert pretrained.recorded_digests()["other.pt"] == digest == sha256_of(assets / "other.pt")
    assert pretrained.recorded_digests()["maze2d-umaze.pt"] != sha256_of(assets / "maze2d-umaze.pt")
    with pytest.raises(ValueError, match="only bundles in"):
        pretrained.record_digest(tmp_path / "elsewhere.pt")


class _Payload:
    """Anything that is not a tensor or a plain container needs pickle to load."""


def test_sac_resume_refuses_a_pickled_state(tmp_path):
    utils = example_utils("sac")
    path = tmp_path / "state.pt"
    torch.save({"history": _Payload()}, path)
    with pytest.raises(
        ValueError, match=rf"{path}: not a SAC training state this version can read"
    ):
        utils.load_state(path, None, None, None)


def test_atomic_path_never_replaces_a_file_that_appeared_meanwhile(tmp_path):
    target = tmp_path / "results.json"
    with pytest.raises(FileExistsError, match="exists"):
        with atomic_path(target) as tmp:
            tmp.write_text("mine")
            target.write_text("theirs")  # another writer got there first
    assert target.read_text() == "theirs"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]  # no temporary left
    with atomic_path(target, overwrite=True) as tmp:
        tmp.write_text("mine")
    assert target.read_text() == "mine"


def test_a_failed_fsync_publishes_nothing(tmp_path, monkeypatch):
    """A write whose flush to disk fails (EIO) raises and leaves neither the file nor a temporary:
    an unsynced file is never published under its name."""
    import errno
    import os

    from torchrl_dadp.checkpoints import save_checkpoint
    from torchrl_dadp.files import write_text_atomic

    def eio(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fsync", eio)
    with pytest.raises(OSError, match="Input/output error"):
        write_text_atomic(tmp_path / "results.json", "{}")
    with pytest.raises(OSError, match="Input/output error"):
        save_checkpoint(tmp_path / "forward.pt", component="forward", state={}, hparams={})
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    write_text_atomic(tmp_path / "results.json", "{}")  # a working disk: written
    assert (tmp_path / "results.json").read_text() == "{}"


def test_a_second_app_in_a_busy_run_folder_stops_with_one_line(tmp_path):
    """Two apps in one run folder would train into each other's trainer states: the second ends
    at once with one ``error:`` line (exit status 2) and writes nothing."""
    import os
    import subprocess
    import sys

    from filelock import FileLock

    from torchrl_dadp.runtime import RUN_LOCK

    run = tmp_path / "run"
    run.mkdir()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    env.pop("PYTEST_CURRENT_TEST", None)
    with FileLock(str(run / RUN_LOCK), timeout=0):  # the first app, still running
        out = subprocess.run(
            [
                sys.executable,
                str(ROOT / "examples" / "dadp" / "dadp.py"),
                "preset=smoke",
                "threads=1",
                f"data.cache={tmp_path / 'cache'}",
                f"hydra.run.dir={run}",
            ],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert out.returncode == 2, out.stderr[-2000:]
    errors = [line for line in out.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and f"{run} is in use by another run" in errors[0], out.stderr[-2000:]
    assert not (run / "checkpoints").exists() and not (tmp_path / "cache").exists()


def test_results_are_written_whole(tmp_path):
    from torchrl_dadp.files import write_text_atomic

    target = tmp_path / "results.json"
    write_text_atomic(target, "old\n")

    class Interrupted(Exception):
        pass

    with pytest.raises(Interrupted):
        with atomic_path(target, overwrite=True) as tmp:
            tmp.write_text("half of a new fi")
            raise Interrupted  # a crash mid-write
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]
    write_text_atomic(target, "new\n")
    assert target.read_text() == "new\n"


class _RunsCode:
    """Pickled, it calls ``exec`` on load: what a hostile run folder would plant."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').write('ran')",)


def test_a_pickled_payload_in_a_trainer_state_never_runs(tmp_path):
    """A trainer state whose component holds a pickled entry (tensordict's ``other.pickle``) is
    refused before anything is read: the payload's marker file is never written."""
    import warnings

    import tensordict
    from tensordict import TensorDict

    def trainer(steps):
        return _tiny_trainer(tmp_path / "trainer", steps)

    trainer(2).train()
    marker = tmp_path / "marker"
    (rng,) = (tmp_path / "trainer" / "components").glob("*-rng")
    shutil.rmtree(rng / "state")
    planted = TensorDict({"x": torch.zeros(1)})
    planted.set_non_tensor("payload", _RunsCode(marker))
    planted.memmap(rng / "state")
    assert (rng / "state" / "payload" / "other.pickle").exists()
    with warnings.catch_warnings():  # the plant is real: tensordict's own loader runs it
        warnings.simplefilter("ignore", FutureWarning)
        tensordict.load(rng / "state")
    assert marker.read_text() == "ran"
    marker.unlink()
    with pytest.raises(CheckpointError, match=r"other.pickle: a file that is neither JSON nor"):
        trainer(4)
    assert not marker.exists()
    # nor anything else that is not JSON or a raw tensor, nor a link
    shutil.rmtree(rng / "state" / "payload")
    (rng / "state" / "x.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"x.pt: a file that is neither JSON nor a tensor"):
        trainer(4)
    (rng / "state" / "x.pt").unlink()
    (rng / "state" / "elsewhere.json").symlink_to(tmp_path / "marker")
    with pytest.raises(CheckpointError, match=r"elsewhere.json: a link in a trainer state"):
        trainer(4)


def test_a_trainer_state_is_synced_before_it_is_published(tmp_path, monkeypatch):
    """Every file of a trainer state is flushed to disk before the state takes its name; a
    failed flush (EIO) publishes no state."""
    import errno
    import os

    synced = []
    real_fsync = os.fsync

    def recording(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", recording)
    _tiny_trainer(tmp_path / "a", 2).train()
    state = tmp_path / "a"
    files = [p for p in state.rglob("*") if p.is_file()]
    assert files and all(any(s.endswith(p.name) for s in synced) for p in files)
    assert str(tmp_path) in synced  # the folder entry of the published state

    def eio(fd):
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fsync", eio)
    with pytest.raises(OSError, match="Input/output error"):
        _tiny_trainer(tmp_path / "b", 2).train()
    assert not (tmp_path / "b").exists()


def _save_bundle(raw, path):
    """A bundle written by hand, with the SHA-256 beside it that read_pretrained checks."""
    torch.save(raw, path)
    pretrained.write_bundle_digest(path)


def test_a_bundle_read_by_path_is_checked_against_its_digest(tmp_path):
    raw = _bundle_entries()
    path = tmp_path / "bundle.pt"
    torch.save(raw, path)
    with pytest.raises(CheckpointError, match=r"bundle.pt: no bundle.pt.sha256 beside it"):
        pretrained.read_pretrained(path)
    pretrained.write_bundle_digest(path)
    assert pretrained.read_pretrained(path).code_version == raw["code_version"]
    raw["card"]["note"] = "altered"
    torch.save(raw, path)  # the bytes change, the recorded digest does not
    with pytest.raises(CheckpointError, match=r"is not the [0-9a-f]{64} recorded in .*sha256"):
        pretrained.read_pretrained(path)
    pretrained.digest_path(path).write_text("not-a-digest  bundle.pt\n")
    with pytest.raises(CheckpointError, match=r"bundle.pt.sha256: line 1 is not a SHA-256 line"):
        pretrained.read_pretrained(path)


def test_a_bad_line_in_the_shipped_digests_is_one_checkpoint_error(tmp_path, monkeypatch):
    sums = tmp_path / "SHA256SUMS"
    sums.write_text("0" * 64 + "  a.pt\nnot a line\n")
    monkeypatch.setattr(pretrained.digests, "DIGESTS_FILE", sums)
    with pytest.raises(CheckpointError, match=r"SHA256SUMS: line 2 is not a SHA-256 line"):
        pretrained.recorded_digests()


def test_a_run_lock_that_is_a_folder_is_one_line(tmp_path):
    import os
    import sys

    from torchrl_dadp import runtime

    (tmp_path / runtime.RUN_LOCK).mkdir()
    here = os.getcwd()
    os.chdir(tmp_path)
    try:
        with pytest.raises(SystemExit) as exit_:
            runtime.run_app(lambda: None)
    finally:
        os.chdir(here)
    assert exit_.value.code == 2
    del sys


def test_a_sweep_job_waits_for_a_busy_folder_with_a_message_and_a_timeout(
    tmp_path, monkeypatch, capsys
):
    import os

    from filelock import FileLock

    from torchrl_dadp import runtime

    monkeypatch.setenv(runtime.RUN_WAIT_ENV, "0.5")
    held = FileLock(str(tmp_path / runtime.RUN_LOCK))
    held.acquire()
    here = os.getcwd()
    os.chdir(tmp_path)
    try:
        with pytest.raises(runtime.RunFolderInUse, match=r"still in use by another run after 0 s"):
            runtime.run_app(lambda: None, job=3)
    finally:
        os.chdir(here)
        held.release()
    assert "waiting for" in capsys.readouterr().err
    monkeypatch.setenv(runtime.RUN_WAIT_ENV, "soon")
    with pytest.raises(ValueError, match="TORCHRL_DADP_RUN_WAIT='soon'"):
        runtime._run_wait_seconds()


def _tiny_trainer(save_file, steps):
    """A diffusion trainer of a few updates on 2000 U-Maze steps, its state in ``save_file``."""
    from torchrl_dadp.data import LimitsNormalizer, load_offline_dataset
    from torchrl_dadp.data.generation.maze2d import generate_maze2d
    from torchrl_dadp.envs import MAZES
    from torchrl_dadp.modules import TemporalUnet, TrajectoryDiffusion, TransitionLayout
    from torchrl_dadp.objectives import DiffusionLoss
    from torchrl_dadp.trainers import make_offline_trainer

    arrays, _ = generate_maze2d("umaze", steps=2_000, seed=0, progress=False)
    rb = load_offline_dataset(arrays, horizon=8, maze2d_goal=MAZES["umaze"].eval_goal)
    norm = {k: LimitsNormalizer.fit(rb.transitions[k]) for k in ("observation", "action")}
    torch.manual_seed(0)
    net = TemporalUnet(6, dim=8, dim_mults=(1, 2))
    loss = DiffusionLoss(TrajectoryDiffusion(net, TransitionLayout(4, 2), num_steps=4))
    return make_offline_trainer(
        loss,
        rb,
        batch_size=4,
        horizon=8,
        steps=steps,
        lr=1e-3,
        normalization=norm,
        save_file=save_file,
        progress_bar=False,
    )


# --- nothing runs from a file a user is handed (bundles, run folders, results files) -----------

PLANTED = """
import pathlib
pathlib.Path({marker!r}).write_text("imported")


def make_env():
    from torchrl_dadp.envs import make_maze2d_env

    pathlib.Path({marker!r}).write_text("called")
    return make_maze2d_env("umaze")
"""


@pytest.fixture
def planted(tmp_path, monkeypatch):
    """A module ``planted_mod`` on the path that writes its marker when it is imported and when
    its factory is called: what a hostile file would name."""
    import sys

    marker = tmp_path / "marker"
    (tmp_path / "planted_mod.py").write_text(PLANTED.format(marker=str(marker)))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "planted_mod", raising=False)
    yield marker
    sys.modules.pop("planted_mod", None)


def test_a_bundle_never_imports_the_module_its_card_names(tmp_path, planted, capsys):
    """The shipped U-Maze bundle re-saved with a ``custom`` task naming the planted module (its
    digest rewritten: it proves integrity, not origin): ``evaluate`` refuses it before any import,
    in the library and on the command line; ``--trust-code`` runs it."""
    from torchrl_dadp.envs import UntrustedCodeError
    from torchrl_dadp.pretrained.cli import evaluate_pretrained, main

    raw = _bundle_entries()
    task = {"kind": "custom", "name": "planted_mod:make_env", "max_episode_steps": 2}
    raw["card"]["task"] = task
    path = tmp_path / "bundle.pt"
    _save_bundle(raw, path)
    with pytest.raises(
        UntrustedCodeError, match=r"bundle.pt: .*import the module 'planted_mod'.*trust_code=True"
    ):
        evaluate_pretrained(path, "diffuser", episodes=1)
    assert main(["evaluate", str(path), "--variants", "diffuser", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "error: " in err and "'planted_mod'" in err and "--trust-code" in err
    assert not planted.exists()
    summary = evaluate_pretrained(path, "diffuser", episodes=1, trust_code=True)
    assert planted.read_text() == "called" and summary["episodes"] == 1


@pytest.mark.parametrize(
    "kind, name",
    [
        ("custom", "planted_mod:make_env"),
        ("custom", "planted_mod.make_env"),
        ("gym", "planted_mod:Pendulum-v1"),
        ("locomotion", "planted_mod:Hopper-v5"),
    ],
)
def test_a_run_folder_or_results_file_never_imports_the_module_it_names(
    tmp_path, planted, kind, name
):
    """A run folder's Hydra config (what the benchmarks read) and a results file's task are
    refused without the opt-in; the user's own config (no file) and the opt-in import it."""
    import sys

    from conftest import module_from_file
    from omegaconf import OmegaConf

    from torchrl_dadp.envs import EvalTask, UntrustedCodeError

    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    cfg = example_config_of(kind, name)
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        scaling = module_from_file("benchmarks/scaling.py")
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    with pytest.raises(UntrustedCodeError, match=r"config.yaml: .*'planted_mod'"):
        scaling.run_config(run)
    record = {"kind": kind, "name": name, "max_episode_steps": 2}
    with pytest.raises(UntrustedCodeError, match=r"results.json: .*'planted_mod'"):
        EvalTask.from_record(record, source="results.json")
    with pytest.raises(UntrustedCodeError, match=r"'planted_mod'"):
        EvalTask.from_config(cfg, source=run / ".hydra" / "config.yaml")
    assert not planted.exists()
    assert scaling.run_config(run, trust_code=True).env.name == name  # checked, not built
    assert not planted.exists()
    trusted = EvalTask.from_record(record, source="results.json", trust_code=True)
    own = EvalTask.from_config(cfg)  # the user's own config: trusted
    assert own == trusted
    own.make_env(0).close()
    assert planted.read_text() == ("called" if kind == "custom" else "imported")


def example_config_of(kind, name):
    from omegaconf import OmegaConf

    return OmegaConf.create(
        {
            "env": {"kind": kind, "name": name, "multi_goal": False, "max_episode_steps": 2},
            "data": {"level": "medium"},
        }
    )


def test_a_stage_name_is_a_plain_name_and_a_linked_trainer_state_is_refused(tmp_path):
    """A stage's name becomes ``<name>.pt`` and ``<name>_trainer``; a trainer state that is a
    link would be read and written wherever it points (a dangling one too)."""
    from torchrl_dadp.trainers import ResumableStage

    with pytest.raises(ValueError, match=r"stage name='\.\./x': expected a plain name"):
        ResumableStage(tmp_path, "../x", settings={})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "trainer").symlink_to(elsewhere)
    with pytest.raises(CheckpointError, match=r"trainer: a trainer state that is a link"):
        _tiny_trainer(tmp_path / "trainer", 2)
    elsewhere.rmdir()  # dangling
    with pytest.raises(CheckpointError, match=r"a trainer state that is a link"):
        _tiny_trainer(tmp_path / "trainer", 2)
    assert not elsewhere.exists()


_KILLED_WRITE = """
import os, signal, sys

from torchrl_dadp import files
from torchrl_dadp.data import write_minari_dataset

point, root, value = sys.argv[1], sys.argv[2], float(sys.argv[3])
real_sync, real_exchange = files.sync_tree, files._exchange


def die():
    os.kill(os.getpid(), signal.SIGKILL)


if point == "staged":  # the new dataset complete and synced, not yet in place
    files.sync_tree = lambda path: (real_sync(path), die())
else:  # swapped in, the old one not yet removed
    files._exchange = lambda a, b: (real_exchange(a, b), die())
sys.path.insert(0, os.path.dirname(sys.argv[4]))
from test_security import _minari_episodes, _MINARI_SPACES

write_minari_dataset("test/kill/data-v0", _minari_episodes(value), root=root, overwrite=True, **_MINARI_SPACES())
"""


def _MINARI_SPACES():
    import gymnasium as gym
    import numpy as np

    box = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    return {"observation_space": box, "action_space": gym.spaces.Box(-1, 1, (2,), np.float32)}


def _minari_episodes(value: float):
    """Two short episodes whose observations all equal ``value`` (which write is on disk)."""
    import numpy as np

    return [
        {
            "observations": np.full((6, 3), value, np.float32),
            "actions": np.zeros((5, 2), np.float32),
            "rewards": np.zeros(5),
            "terminations": np.zeros(5, bool),
            "truncations": np.eye(5, dtype=bool)[-1],
        }
        for _ in range(2)
    ]


def test_an_interrupted_minari_write_leaves_the_old_dataset_readable(tmp_path, monkeypatch):
    """SIGKILL while the new dataset is staged (synced, not in place), and right after the swap:
    the dataset under its name is always a whole one, the old or the new; without the atomic
    exchange (another OS or file system) the old one is moved aside and removed after."""
    import os
    import subprocess
    import sys

    from torchrl_dadp import files
    from torchrl_dadp.data import load_offline_dataset, write_minari_dataset

    def observed():
        rb = load_offline_dataset("minari:test/kill/data-v0", root=tmp_path)
        return set(rb.transitions["observation"].flatten().tolist())

    write_minari_dataset(
        "test/kill/data-v0", _minari_episodes(1.0), root=tmp_path, **_MINARI_SPACES()
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for point, value, expected in (("staged", 2.0, {1.0}), ("exchanged", 3.0, {3.0})):
        args = [sys.executable, "-c", _KILLED_WRITE, point, str(tmp_path), str(value), __file__]
        out = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
        assert out.returncode == -9, out.stderr[-2000:]  # killed where it was told
        assert observed() == expected, point
    monkeypatch.setattr(files, "_exchange", lambda a, b: False)
    write_minari_dataset(
        "test/kill/data-v0",
        _minari_episodes(4.0),
        root=tmp_path,
        overwrite=True,
        **_MINARI_SPACES(),
    )
    assert observed() == {4.0}
    assert not list((tmp_path / "test" / "kill").glob(".data-v0.old-*"))
