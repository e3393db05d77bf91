"""The API reference (``docs/api``) builds from the docstrings with warnings as errors, and its
checks hold: a public name without a docstring or a broken cross-reference fails the build."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXT = ROOT / "docs" / "api" / "_ext"


def _sphinx(source: Path, out: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
    command += ["-d", str(out / "doctrees"), str(source), str(out / "html")]
    return subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=ROOT)


def test_the_api_reference_builds_without_a_warning(tmp_path):
    out = _sphinx(ROOT / "docs" / "api", tmp_path)
    assert out.returncode == 0, out.stderr[-5000:]
    html = tmp_path / "html"
    pages = {p.stem for p in html.glob("*.html")}
    for page in ("modules", "objectives", "data", "envs", "trainers", "pretrained", "runtime"):
        assert page in pages, page  # one page per package
    modules = (html / "modules.html").read_text()
    assert 'id="torchrl_dadp.modules.DADPPlanner"' in modules
    assert "Eq. 18" in modules or "Eqs. 18" in modules  # the paper's equations, named
    assert 'id="torchrl_dadp.objectives.DynamicsVAELoss"' in (html / "objectives.html").read_text()


def _project(tmp_path: Path, body: str) -> Path:
    """A one-page Sphinx project over ``probe.py`` with the reference's checks."""
    tmp_path.mkdir(parents=True)
    (tmp_path / "probe.py").write_text(body)
    (tmp_path / "conf.py").write_text(
        "import sys\n"
        f"sys.path[:0] = [{str(tmp_path)!r}, {str(EXT)!r}]\n"
        "extensions = ['sphinx.ext.autodoc', 'sphinx.ext.napoleon', 'require_docstrings']\n"
        "nitpicky = True\n"
        "autodoc_default_options = {'members': True, 'undoc-members': True}\n"
    )
    (tmp_path / "index.rst").write_text("Probe\n=====\n\n.. automodule:: probe\n")
    return tmp_path


def test_a_public_name_without_a_docstring_fails_the_build(tmp_path):
    documented = '"""A module."""\n\n\ndef documented():\n    """What it does."""\n'
    ok = _sphinx(_project(tmp_path / "ok", documented), tmp_path / "ok_out")
    assert ok.returncode == 0, ok.stderr
    body = (
        documented
        + "\n\ndef bare():\n    pass\n\n\nclass Thing:\n    pass\n\n\ndef _private():\n    pass\n"
    )
    out = _sphinx(_project(tmp_path / "bare", body), tmp_path / "bare_out")
    assert out.returncode != 0
    assert "function probe.bare has no docstring" in out.stderr
    assert "class probe.Thing has no docstring" in out.stderr
    assert "_private" not in out.stderr


def test_a_broken_cross_reference_fails_the_build(tmp_path):
    body = '"""A module."""\n\n\ndef documented():\n    """Like :class:`probe.Missing`."""\n'
    out = _sphinx(_project(tmp_path / "ref", body), tmp_path / "ref_out")
    assert out.returncode != 0
    assert "probe.Missing" in out.stderr and "not found" in out.stderr
