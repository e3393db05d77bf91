"""Hostile or damaged files are refused: no pickled code is loaded, names never become paths
outside their folder, malformed or altered bundles are one CheckpointError, writes are whole."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest
import torch
from conftest import example_utils

from torchrl_dadp import pretrained
from torchrl_dadp.checkpoints import CheckpointError, read_run_planner
from torchrl_dadp.files import atomic_path, check_file_name, sha256_of

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [
    p
    for folder in ("torchrl_dadp", "examples", "benchmarks", "sota-check", "test")
    for p in (ROOT / folder).rglob("*.py")
]


def test_no_file_is_loaded_with_pickle():
    """Every ``torch.load`` passes ``weights_only=True`` (a crafted checkpoint in a run folder
    would otherwise run code when it is read); nothing passes the other value."""
    unsafe = "weights_only=" + "False"
    offenders, unpinned = [], []
    for path in SOURCES:
        text = path.read_text()
        if unsafe in text:
            offenders.append(str(path.relative_to(ROOT)))
        for node in ast.walk(ast.parse(text)):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "load"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "torch"
            ):
                flag = {k.arg: k.value for k in node.keywords}.get("weights_only")
                if not (isinstance(flag, ast.Constant) and flag.value is True):
                    unpinned.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, offenders
    assert not unpinned, f"torch.load without weights_only=True: {unpinned}"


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
            r"component 'forward' has no readable weights",
        ),
        (lambda raw: raw.update(format="something else"), "not a pretrained planner bundle"),
    ],
)
def test_every_malformed_bundle_is_one_checkpoint_error(tmp_path, damage, message):
    raw = _bundle_entries()
    damage(raw)
    path = tmp_path / "bundle.pt"
    torch.save(raw, path)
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
    monkeypatch.setattr(pretrained, "PRETRAINED_DIR", assets)
    monkeypatch.setattr(pretrained, "DIGESTS_FILE", assets / "SHA256SUMS")
    pretrained.read_pretrained("pretrained:maze2d-umaze")  # the recorded bytes load
    data = bytearray((assets / "maze2d-umaze.pt").read_bytes())
    data[len(data) // 2] ^= 0x01
    (assets / "maze2d-umaze.pt").write_bytes(bytes(data))
    with pytest.raises(
        CheckpointError, match="is not the .* recorded in .*corrupted or was replaced"
    ):
        pretrained.read_pretrained("pretrained:maze2d-umaze")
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
