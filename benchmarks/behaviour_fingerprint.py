"""Exact outputs of the shipped planners, to show that a refactor changed no behaviour.

    python benchmarks/behaviour_fingerprint.py [--threads 1] [--out fingerprint.json]
    python benchmarks/behaviour_fingerprint.py --compare before.json after.json

For each shipped bundle and each of its planners (the paper's variants and the named ones), with
``torch.manual_seed(0)`` before each: the plans and actions of a short closed-loop rollout from a
seeded env (``--steps`` steps, two envs, the planner's own replanning, TorchRL's ``rollout``), and
one planning call from the rollout's first observations under the deterministic exploration type.
Every tensor is recorded by its SHA-256 over the raw float32 bytes and its float64 sum, so two
runs agree only when every digit does. Results hold for one machine and one thread count: compare
runs made on the same machine with the same ``--threads``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

import torch
from torchrl.envs import InitTracker
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_dadp import load_planner
from torchrl_dadp.envs import EvalTask
from torchrl_dadp.pretrained import available_pretrained, read_pretrained


def _digest(x: torch.Tensor) -> dict:
    x = x.detach().to(torch.float32).contiguous().cpu()
    return {
        "sha256": hashlib.sha256(x.numpy().tobytes()).hexdigest(),
        "sum": float(x.double().sum()),
        "shape": list(x.shape),
    }


# beside every bundle's own planners: each action rule, alignment option and warm start once
EXTRA = [
    ("dadp-f", {"action_mode": "track"}),
    ("dadp-f", {"action_mode": "inverse", "inverse_index": "nearest"}),
    ("dadp-f", {"replan_every": 4, "warm_start": 3}),
    ("dadp-f", {"projection_steps": 5, "projection_proximity": 1.0}),
    ("dadp-f", {"rollout": "track"}),
    ("dadp-f", {"guide_target": "x0-denoiser", "beta_forward": 1.0}),
    ("dadp-f", {"schedule": "gated", "gate_steps": 1, "final_step": "clipped", "n_guide_steps": 3}),
    ("dadp-f", {"ranking": "rollout", "num_candidates": 3}),
]


def fingerprint(name: str, steps: int) -> dict:
    source = f"pretrained:{name}"
    bundle = read_pretrained(source)
    task = EvalTask.from_record(bundle.card["task"], source=bundle.origin)
    payload = bundle.planner_payload()
    variants = payload.get("variants") or ["diffuser", "dadp-f", "dadp-i"]
    out = {}
    rows = [(v, {}) for v in dict.fromkeys([*variants, *sorted(payload.get("named", {}))])]
    for variant, changes in rows + EXTRA:
        if task.kind != "maze2d" and changes.get("action_mode") == "track":
            continue  # Maze2D's rule (positions and velocities)
        env = task.make_env(0)
        planner = load_planner(source, variant, action_spec=env.action_spec, **changes)
        env = env.append_transform(InitTracker()).append_transform(planner.make_tensordict_primer())
        torch.manual_seed(0)
        rollout = env.rollout(steps, planner, break_when_any_done=False)
        record = {
            "actions": _digest(rollout["action"]),
            "plans": _digest(rollout["planner", "trajectory"]),
        }
        obs = rollout["observation"][:1].expand(2, -1).clone()
        goal = None
        if planner.goal_key is not None:
            goal = rollout[planner.goal_key][:1].expand(2, -1).clone()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            record["plan_deterministic"] = _digest(planner.proposal(obs, goal))
        out[variant + "".join(f" {k}={v}" for k, v in changes.items())] = record
        env.close()
    return out


def compare(before: Path, after: Path) -> int:
    a, b = (json.loads(Path(p).read_text()) for p in (before, after))
    if a["threads"] != b["threads"]:
        print(f"error: threads differ ({a['threads']} vs {b['threads']})", file=sys.stderr)
        return 2
    diffs = []
    for name in sorted(set(a["bundles"]) | set(b["bundles"])):
        pa, pb = a["bundles"].get(name, {}), b["bundles"].get(name, {})
        for variant in sorted(set(pa) | set(pb)):
            for what in sorted(set(pa.get(variant, {})) | set(pb.get(variant, {}))):
                x = pa.get(variant, {}).get(what)
                y = pb.get(variant, {}).get(what)
                same = x is not None and y is not None and x["sha256"] == y["sha256"]
                print(f"{'same' if same else 'DIFFERENT'}  {name} {variant} {what}")
                diffs += [] if same else [(name, variant, what)]
    print(f"{len(diffs)} difference(s)")
    return 1 if diffs else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--bundles", nargs="*", default=None, help="default: every shipped one")
    parser.add_argument("--out", type=Path, default=Path("fingerprint.json"))
    parser.add_argument("--compare", type=Path, nargs=2, metavar=("BEFORE", "AFTER"))
    args = parser.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    torch.set_num_threads(args.threads)
    names = args.bundles or sorted(available_pretrained())
    payload = {
        "threads": args.threads,
        "steps": args.steps,
        "bundles": {name: fingerprint(name, args.steps) for name in names},
    }
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, args.out)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
