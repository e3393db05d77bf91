"""Exact outputs of the apps' training and evaluation, to show that a refactor changed no behaviour.

    python benchmarks/training_fingerprint.py [--tree DIR] --out fingerprint.json
    python benchmarks/training_fingerprint.py --compare before.json after.json

Runs, with the code of ``--tree`` (a checkout of any commit; default: this one), the DADP app end to
end on a small U-Maze setting (``preset=smoke`` with J, both VAEs and 40 diffusion updates, one
thread) and the IQL baseline (40 updates), then records the SHA-256 of every tensor of every
checkpoint the DADP run writes and every variant's evaluation returns, and the baseline's returns.
Two trees agree only when training batches, updates and evaluation agree to the last bit: compare
runs made on one machine with one thread count. :mod:`behaviour_fingerprint` checks the shipped
planners the same way.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]

DADP = [
    "preset=smoke",
    "threads=1",
    "return_model.enabled=true",
    "dynamics.steps=40",
    "return_model.steps=40",
    "diffusion.steps=40",
]
IQL = [
    "algo=iql",
    "threads=1",
    "data.steps=5000",
    "optim.steps=40",
    "optim.batch_size=32",
    "eval.episodes=2",
    "env.max_episode_steps=50",
]


def _tensors(tree, prefix=""):
    if isinstance(tree, torch.Tensor):
        yield prefix, tree
    elif isinstance(tree, dict):
        for k, v in tree.items():
            yield from _tensors(v, f"{prefix}/{k}")


def _digest(path: Path) -> dict:
    payload = torch.load(path, map_location="cpu", weights_only=True)
    return {
        key: hashlib.sha256(t.detach().contiguous().cpu().numpy().tobytes()).hexdigest()
        for key, t in _tensors(payload)
    }


def _run(tree: Path, app: str, args: list[str], cwd: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, str(tree / "examples" / app), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
    )
    if out.returncode:
        raise SystemExit(f"{app} failed:\n{out.stdout[-2000:]}{out.stderr[-2000:]}")


def fingerprint(tree: Path) -> dict:
    with tempfile.TemporaryDirectory(prefix="training-fingerprint-") as tmp:
        tmp = Path(tmp)
        cache = f"data.cache={tmp / 'cache'}"
        _run(tree, "dadp/dadp.py", [*DADP, cache, f"hydra.run.dir={tmp / 'dadp'}"], tmp)
        _run(tree, "baselines/offline.py", [*IQL, cache, f"hydra.run.dir={tmp / 'iql'}"], tmp)
        out = {}
        for ckpt in sorted((tmp / "dadp" / "checkpoints").glob("*.pt")):
            out[f"dadp {ckpt.name}"] = _digest(ckpt)
        variants = json.loads((tmp / "dadp" / "results.json").read_text())["variants"]
        out["dadp returns"] = {v: s["return_mean"] for v, s in variants.items()}
        iql = json.loads((tmp / "iql" / "results.json").read_text())
        out["iql returns"] = {"return_mean": iql["return_mean"], "scores": iql["scores"]}
        return out


def compare(a: dict, b: dict) -> int:
    differ = 0
    for key in sorted(a.keys() | b.keys()):
        same = a.get(key) == b.get(key)
        differ += not same
        print(f"{'same ' if same else 'DIFF '} {key}")
    print(f"{differ} difference(s)")
    return 1 if differ else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, default=ROOT, help="the checkout whose code runs")
    parser.add_argument("--out", type=Path)
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = parser.parse_args(argv)
    if args.compare:
        return compare(*(json.loads(p.read_text()) for p in args.compare))
    result = fingerprint(args.tree.resolve())
    text = json.dumps(result, indent=1, sort_keys=True)
    if args.out:
        args.out.write_text(text + "\n")
        print(f"written {args.out}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
