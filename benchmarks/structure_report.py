"""The package's structure at one or more commits: files, line counts, the largest classes and
the longest functions of the library and of the apps.

    python benchmarks/structure_report.py 9df667f HEAD

Reads each commit's tree with ``git show`` (no checkout), so any two commits compare side by side.
"""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str:
    return subprocess.run(
        ["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=True
    ).stdout


def report(rev: str, top: int) -> dict:
    files = [
        f
        for f in _git("ls-tree", "-r", "--name-only", rev, "torchrl_dadp", "examples").split()
        if f.endswith(".py")
    ]
    lines, classes, functions = {}, [], []
    for name in files:
        source = _git("show", f"{rev}:{name}")
        lines[name] = source.count("\n")
        for node in ast.walk(ast.parse(source)):
            size = getattr(node, "end_lineno", 0) - getattr(node, "lineno", 0) + 1
            if isinstance(node, ast.ClassDef):
                classes.append((size, f"{name}::{node.name}"))
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                functions.append((size, f"{name}::{node.name}"))
    library = {k: v for k, v in lines.items() if k.startswith("torchrl_dadp/")}
    apps = [f for f in functions if f[1].startswith("examples/")]
    return {
        "rev": _git("rev-parse", "--short", rev).strip(),
        "library files": len(library),
        "library lines": sum(library.values()),
        "app files": len(lines) - len(library),
        "app lines": sum(lines.values()) - sum(library.values()),
        "largest files": sorted(((v, k) for k, v in library.items()), reverse=True)[:top],
        "largest classes": sorted(classes, reverse=True)[:top],
        "longest library functions": sorted(
            (f for f in functions if f[1].startswith("torchrl_dadp/")), reverse=True
        )[:top],
        "longest app functions": sorted(apps, reverse=True)[:top],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revs", nargs="+", help="commits (e.g. 9df667f HEAD)")
    parser.add_argument("--top", type=int, default=6)
    args = parser.parse_args(argv)
    for rev in args.revs:
        out = report(rev, args.top)
        print(f"## {rev} ({out['rev']})")
        for key in ("library files", "library lines", "app files", "app lines"):
            print(f"- {key}: {out[key]}")
        for key in (
            "largest files",
            "largest classes",
            "longest library functions",
            "longest app functions",
        ):
            print(f"- {key}: " + "; ".join(f"{name} ({size})" for size, name in out[key]))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
