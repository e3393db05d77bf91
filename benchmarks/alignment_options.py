"""The alignment options and action rules, measured on one trained planner in the simulator.

    python benchmarks/alignment_options.py [--source pretrained:maze2d-umaze] [--episodes 20] \
        [--seed 100] [--rows NAME ...] [--check-plans 60] [--out docs/results/alignment_umaze.json]
    python benchmarks/alignment_options.py --source RUN --plans-only DATA.hdf5 --states 32 --rows ...

Every row is a variant and :class:`~torchrl_dadp.modules.PlannerSpec` changes on the same trained
parts (no retraining). Each is evaluated on the same episodes (``evaluate_batched``, env k seeded
with TorchRL's k-th seed from ``--seed``) with the same sampling noise (``torch.manual_seed(seed)``
before each row: common random numbers), and the plans made in those episodes (up to
``--check-plans``) are replayed transition by transition in the true simulator
(:func:`~torchrl_dadp.envs.check_plans`). Per row: score (mean ± s.e.), success, time to goal, sim E
(total and its first transition, normalized units), E^F / E^I of the same plans under the VAEs,
planned segments crossing a wall, and seconds per plan (the planner's planning calls alone, divided
by the plans they made). Results are written to ``--out`` (JSON, rewritten after every row, so an
interrupted sweep keeps its rows) and printed as a markdown table. ``--seed 100`` is the project's
validation episodes; report on others (docs/alignment.md).

``--plans-only DATA`` (locomotion, where full-length closed-loop episodes at DDPM-20 take many
minutes each): no episodes; every row plans once from the same ``--states`` start states drawn from
the dataset (seeded by ``--seed``) with the same noise, and only the plans are checked.
``--source`` is a pretrained bundle or an ``examples/dadp/dadp.py`` run folder.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from pathlib import Path

import h5py
import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from torchrl_dadp import load_planner
from torchrl_dadp.envs import (
    EvalTask,
    check_plans,
    claim_verdict,
    evaluate_planner,
    make_simulator,
    mean_se,
)
from torchrl_dadp.modules import stable_max_variance
from torchrl_dadp.modules.planner import parse_changes
from torchrl_dadp.pretrained import read_pretrained

FOLLOW = {}  # the bundle's own execution (Maze2D: follow, replanning every 32 steps)
R4 = {"replan_every": 4, "warm_start": 7}  # frequent replanning, warm-started 8 of 32 steps
R4_COLD = {"replan_every": 4}
NEAREST = {"inverse_index": "nearest"}
FINAL_ONLY = {"schedule": "gated", "gate_steps": 1, "final_step": "clipped"}  # the last step alone

# name: (variant, settings); "max_variance": "rule" is replaced by stable_max_variance at β
ROWS = {
    # follow: a PD controller along the planned path (the planned actions never reach the env)
    "diffuser": ("diffuser", FOLLOW),
    "paper": ("dadp-f", FOLLOW),  # Eq. 19 at the bundle's beta_F 0.1
    "paper-b1": ("dadp-f", {"beta_forward": 1.0}),
    "gated4-b10": ("dadp-f", {"beta_forward": 10.0, "schedule": "gated", "gate_steps": 4}),
    "bounded-b10": (
        "dadp-f",
        {"beta_forward": 10.0, "schedule": "bounded", "max_variance": "rule"},
    ),
    "x0-b1": ("dadp-f", {"beta_forward": 1.0, "guide_target": "x0"}),
    "x0den-b1": ("dadp-f", {"beta_forward": 1.0, "guide_target": "x0-denoiser"}),
    "final-b10": ("dadp-f", {"beta_forward": 10.0, "final_step": "clipped"}),  # Eq. 19 at β 10 too
    "final-only-b10": ("dadp-f", {"beta_forward": 10.0, **FINAL_ONLY}),
    "final-only-n10-b10": ("dadp-f", {"beta_forward": 10.0, "n_guide_steps": 10, **FINAL_ONLY}),
    "final-only-n50-b10": ("dadp-f", {"beta_forward": 10.0, "n_guide_steps": 50, **FINAL_ONLY}),
    "project50": ("dadp-f", {"projection_steps": 50}),
    # K candidates ranked by a rollout of their own actions through M_f (goal distance + E^F)
    "rank-rollout-k8": ("dadp-f", {"ranking": "rollout", "num_candidates": 8}),
    "final-only-n10-b10-rank8": (
        "dadp-f",
        {
            "beta_forward": 10.0,
            "n_guide_steps": 10,
            **FINAL_ONLY,
            "ranking": "rollout",
            "num_candidates": 8,
        },
    ),
    "project50-prox1": ("dadp-f", {"projection_steps": 50, "projection_proximity": 1.0}),
    "project50-hold": ("dadp-f", {"projection_steps": 50, "projection_hold": "positions"}),
    "rollout-actions": ("dadp-f", {"rollout": "actions"}),
    "rollout-track": ("dadp-f", {"rollout": "track"}),
    "rollout-track4": ("dadp-f", {"rollout": "track", "rollout_steps": 4}),
    "projectI50": ("dadp-i", {"projection_steps": 50}),
    # the rollout at every denoising step, so the denoiser continues from states that start at s_0
    "rollout-actions-all": ("dadp-f", {"rollout": "actions", "rollout_steps": 32}),
    "rollout-track-all": ("dadp-f", {"rollout": "track", "rollout_steps": 32}),
    "rollout-track-all-mix05": (
        "dadp-f",
        {"rollout": "track", "rollout_steps": 32, "rollout_mix": 0.5},
    ),
    "x0den-b10-bounded": (
        "dadp-f",
        {
            "beta_forward": 10.0,
            "guide_target": "x0-denoiser",
            "schedule": "bounded",
            "max_variance": "rule",
        },
    ),
    # the plan's own actions, replanning every 4 steps (warm start)
    "diffuser/plan-r4": ("diffuser", {"action_mode": "plan", **R4}),
    "paper/plan-r4": ("dadp-f", {"action_mode": "plan", **R4}),
    "rollout-actions/plan-r4": ("dadp-f", {"rollout": "actions", "action_mode": "plan", **R4}),
    "rollout-track/plan-r4": ("dadp-f", {"rollout": "track", "action_mode": "plan", **R4}),
    "project50/plan-r4": ("dadp-f", {"projection_steps": 50, "action_mode": "plan", **R4}),
    "rollout-actions-all/plan-r4": (
        "dadp-f",
        {"rollout": "actions", "rollout_steps": 32, "action_mode": "plan", **R4},
    ),
    "rollout-track-all/plan-r4": (
        "dadp-f",
        {"rollout": "track", "rollout_steps": 32, "action_mode": "plan", **R4},
    ),
    # the inverse rule: a = M_i(reached state, planned next state)
    "diffuser/inverse-r4-cold": ("diffuser", {"action_mode": "inverse", **R4_COLD}),
    "diffuser/inverse-r4": ("diffuser", {"action_mode": "inverse", **R4}),
    "paper/inverse-r4": ("dadp-f", {"action_mode": "inverse", **R4}),
    "rollout-track/inverse-r4": ("dadp-f", {"rollout": "track", "action_mode": "inverse", **R4}),
    "project50/inverse-r4": ("dadp-f", {"projection_steps": 50, "action_mode": "inverse", **R4}),
    # the inverse rule from the planned state nearest the agent (the plan's s_1 may not follow s_0)
    "diffuser/inverse-nearest": ("diffuser", {"action_mode": "inverse", **NEAREST}),
    "paper/inverse-nearest": ("dadp-f", {"action_mode": "inverse", **NEAREST}),
    "final-only-n10-b10/inverse-nearest": (
        "dadp-f",
        {
            "beta_forward": 10.0,
            "n_guide_steps": 10,
            **FINAL_ONLY,
            "action_mode": "inverse",
            **NEAREST,
        },
    ),
    "project50/inverse-nearest": (
        "dadp-f",
        {"projection_steps": 50, "action_mode": "inverse", **NEAREST},
    ),
    "project100/inverse-nearest": (
        "dadp-f",
        {"projection_steps": 100, "action_mode": "inverse", **NEAREST},
    ),
    "final-only-n50-b10/inverse-nearest": (
        "dadp-f",
        {
            "beta_forward": 10.0,
            "n_guide_steps": 50,
            **FINAL_ONLY,
            "action_mode": "inverse",
            **NEAREST,
        },
    ),
    "project50-prox1/inverse-nearest": (
        "dadp-f",
        {"projection_steps": 50, "projection_proximity": 1.0, "action_mode": "inverse", **NEAREST},
    ),
    "diffuser/inverse-nearest-r4": ("diffuser", {"action_mode": "inverse", **NEAREST, **R4}),
    "project50/inverse-nearest-r4": (
        "dadp-f",
        {"projection_steps": 50, "action_mode": "inverse", **NEAREST, **R4},
    ),
    "rollout-track-all/inverse-r4": (
        "dadp-f",
        {"rollout": "track", "rollout_steps": 32, "action_mode": "inverse", **R4},
    ),
}


def _timed(planner) -> dict:
    """Wrap the planner's planning call to add up its seconds and the plans it made."""
    clock = {"seconds": 0.0, "plans": 0}
    plan = planner.proposal.forward

    @functools.wraps(plan)
    def timed(obs, *args, **kwargs):
        start = time.perf_counter()
        out = plan(obs, *args, **kwargs)
        clock["seconds"] += time.perf_counter() - start
        clock["plans"] += obs.shape[0]
        return out

    planner.proposal.forward = timed
    return clock


def _rule_variance(source, task, beta, seed):
    """stable_max_variance of E^F at β on plans of the unaligned planner from evaluation starts."""
    planner = load_planner(source, "diffuser")
    env = task.make_env(seed)
    td = env.reset()
    obs = td["observation"][None].float()
    goal = td["desired_goal"][None].float() if task.kind == "maze2d" else None
    torch.manual_seed(seed)
    plans = planner.proposal(obs.expand(8, -1), None if goal is None else goal.expand(8, -1))
    env.close()
    forward = load_planner(source, "dadp-f").guide.forward_energy
    return stable_max_variance(
        forward,
        planner.proposal.normalize_plans(plans),
        beta=beta,
        generator=torch.Generator().manual_seed(seed),
    )


HOPPER_ROWS = {  # locomotion rows (ROWS' maze rows use the goal; these plan from dataset states)
    "loco/diffuser": ("diffuser", {}),
    "loco/paper": ("dadp-f", {}),
    "loco/paper-b1": ("dadp-f", {"beta_forward": 1.0}),
    "loco/gated4-b1": ("dadp-f", {"beta_forward": 1.0, "schedule": "gated", "gate_steps": 4}),
    "loco/x0-b1": ("dadp-f", {"beta_forward": 1.0, "guide_target": "x0"}),
    "loco/final-only-n10-b10": (
        "dadp-f",
        {"beta_forward": 10.0, "n_guide_steps": 10, **FINAL_ONLY},
    ),
    "loco/project50": ("dadp-f", {"projection_steps": 50}),
    "loco/project50-prox1": ("dadp-f", {"projection_steps": 50, "projection_proximity": 1.0}),
    "loco/rollout-actions": ("dadp-f", {"rollout": "actions"}),
    "loco/rollout-track": ("dadp-f", {"rollout": "track"}),
    "loco/paper-i": ("dadp-i", {}),
}
ROWS.update(HOPPER_ROWS)


def measure_plans(source, name, variant, settings, *, starts, seed, energies, simulator, sample):
    """Plans from ``starts`` alone (no episodes): the simulator check and seconds per plan."""
    planner = load_planner(source, variant, **sample, **settings)
    torch.manual_seed(seed)
    start = time.perf_counter()
    plans = planner.proposal(starts, None)
    seconds = time.perf_counter() - start
    checked = check_plans(
        plans,
        simulator,
        planner.layout,
        normalization=planner.normalization,
        energies=energies,
    )
    return {
        "name": name,
        "variant": variant,
        "settings": settings,
        "score_mean": float("nan"),
        "score_se": float("nan"),
        "plan_check": checked,
        "seconds_per_plan": seconds / len(starts),
        "plans_made": len(starts),
    }


def _task_of(source, trust_code: bool = False) -> EvalTask:
    """The task of a bundle, or of a run folder (its ``results.json``, else its Hydra config);
    one that would import a module named in the file needs ``--trust-code``."""
    if str(source).startswith("pretrained:") or str(source).endswith(".pt"):
        bundle = read_pretrained(source)
        return EvalTask.from_record(
            bundle.card["task"], source=bundle.origin, trust_code=trust_code
        )
    path = Path(source) / "results.json"
    if path.is_file():
        cfg = OmegaConf.create(json.loads(path.read_text())["config"])
    else:
        path = Path(source) / ".hydra" / "config.yaml"
        cfg = OmegaConf.load(path)
    return EvalTask.from_config(cfg, source=path, trust_code=trust_code)


def measure(source, name, variant, settings, *, task, episodes, seed, check, energies, simulator):
    planner = load_planner(source, variant, action_spec=task.make_env(None).action_spec, **settings)
    clock = _timed(planner)
    start = time.perf_counter()
    summary, _, _ = evaluate_planner(
        planner,
        task,
        episodes=episodes,
        seed=seed,  # and the same sampling noise in every row (common random numbers)
        check=check,
        simulator=simulator,
        energies=energies,
    )
    wall = time.perf_counter() - start
    checked = summary["plan_check"]
    return {
        "name": name,
        "variant": variant,
        "settings": settings,
        "score_mean": summary["score_mean"],
        "score_se": summary["score_se"],
        "scores": summary["scores"],
        "plan_check": checked,
        "seconds_per_plan": clock["seconds"] / max(clock["plans"], 1),
        "plans_made": clock["plans"],
        "wall_seconds": wall,
        "fallbacks": planner.fallbacks,
    }


def table(rows: list[dict], reference: str = "diffuser") -> str:
    """The rows as markdown; the paired difference to ``reference`` when it is among them."""
    ref = next((r for r in rows if r["name"] == reference and r.get("scores")), None)
    head = (
        "| row | variant | score | paired Δ | success | time to goal | sim E | first / last transition "
        "| E^F | E^I | crossing a wall | s / plan |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        c = r["plan_check"]
        paired = ""
        if ref is not None and r.get("scores") and len(r["scores"]) == len(ref["scores"]):
            d = [a - b for a, b in zip(r["scores"], ref["scores"])]
            m = sum(d) / len(d)
            se = (sum((x - m) ** 2 for x in d) / max(len(d) - 1, 1)) ** 0.5 / len(d) ** 0.5
            paired = f"{m:+.1f} ± {se:.1f}"
        lines.append(
            f"| {r['name']} | {r['variant']} | {r['score_mean']:.1f} ± {r['score_se']:.1f} | {paired} "
            f"| {100 * c.get('success_rate', float('nan')):.0f} % "
            f"| {c.get('mean_time_to_goal', float('nan')):.1f} "
            f"| {c['sim_e_normalized']:.3f} "
            f"| {c['sim_e_first_normalized']:.3f} / {c['sim_e_last_normalized']:.3f} "
            f"| {c.get('vae_e_forward', float('nan')):.3f} | {c.get('vae_e_inverse', float('nan')):.1f} "
            f"| {100 * c.get('wall_crossing_share', float('nan')):.1f} % | {r['seconds_per_plan']:.3f} |"
        )
    return "\n".join(lines)


def _percent(mean_and_se) -> str:
    """``"89 ± 4 %"``; ``"–"`` where there is no success rate (locomotion)."""
    m, se = mean_and_se
    return "–" if m != m else f"{m:.0f} ± {se:.0f} %"


def pool(paths: list[Path], reference: str = "diffuser") -> str:
    """Several training seeds' results (one JSON each): per row the mean ± s.e. over seeds of the
    seeds' scores, sim E and success, and the paired difference to ``reference`` (per seed, then
    over seeds; and over all episodes), with the claim rule's verdict (both beyond 2 s.e.). Files of
    one seed (the same source and episode seed: rows measured in separate processes) are merged."""
    runs: dict[tuple, dict] = {}
    for p in paths:
        run = json.loads(Path(p).read_text())
        source = run.get("source", str(p))
        if not source.startswith("pretrained:"):  # one run folder, relative or absolute
            source = str(Path(source).resolve())
        key = (source, run.get("seed"))
        if key in runs:
            runs[key]["rows"] += run["rows"]
        else:
            runs[key] = run
    runs = list(runs.values())
    names = [r["name"] for r in runs[0]["rows"]]

    lines = [
        f"{len(runs)} training seeds x {runs[0]['episodes']} episodes; paired Δ to {reference!r}",
        "",
        "| row | score | paired Δ (over seeds) | paired Δ (over episodes) | better / worse "
        "| verdict | success | sim E | Δ sim E | E^F (VAE) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in names:
        per = [{r["name"]: r for r in run["rows"]}[name] for run in runs]
        refs = [{r["name"]: r for r in run["rows"]}[reference] for run in runs]
        score = mean_se([r["score_mean"] for r in per])
        seed_diffs = [r["score_mean"] - b["score_mean"] for r, b in zip(per, refs)]
        diffs = [a - b for r, ref in zip(per, refs) for a, b in zip(r["scores"], ref["scores"])]
        d_seed, d_ep = mean_se(seed_diffs), mean_se(diffs)
        better, worse = sum(d > 0 for d in diffs), sum(d < 0 for d in diffs)
        verdict = "" if name == reference else claim_verdict(seed_diffs, diffs)
        success = mean_se([100 * r["plan_check"].get("success_rate", float("nan")) for r in per])
        sim = mean_se([r["plan_check"]["sim_e_normalized"] for r in per])
        vae = mean_se([r["plan_check"].get("vae_e_forward", float("nan")) for r in per])
        rel = mean_se(
            [
                r["plan_check"]["sim_e_normalized"] / b["plan_check"]["sim_e_normalized"] - 1
                for r, b in zip(per, refs)
            ]
        )
        lines.append(
            f"| {name} | {score[0]:.1f} ± {score[1]:.1f} | {d_seed[0]:+.1f} ± {d_seed[1]:.1f} "
            f"| {d_ep[0]:+.1f} ± {d_ep[1]:.1f} | {better} / {worse} | {verdict} "
            f"| {_percent(success)} | {sim[0]:.3f} ± {sim[1]:.3f} "
            f"| {100 * rel[0]:+.0f} ± {100 * rel[1]:.0f} % "
            f"| {vae[0]:.3f} ± {vae[1]:.3f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="pretrained:maze2d-umaze")
    parser.add_argument(
        "--trust-code", action="store_true", help="let the source's task import what it names"
    )
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=100, help="episode seed (100: validation)")
    parser.add_argument(
        "--rows",
        nargs="*",
        default=[r for r in ROWS if r not in HOPPER_ROWS],
        help=f"from {list(ROWS)}",
    )
    parser.add_argument("--check-plans", type=int, default=60)
    parser.add_argument("--out", type=Path, default=Path("alignment_options.json"))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--plans-only", type=Path, metavar="DATA", help="plan from dataset states only"
    )
    parser.add_argument("--states", type=int, default=32, help="start states of --plans-only")
    parser.add_argument(
        "--sample", nargs="*", default=[], help="PlannerSpec changes of every row, k=v"
    )
    parser.add_argument("--pool", type=Path, nargs="+", help="pool these results (one per seed)")
    parser.add_argument("--reference", default="diffuser", help="the row --pool pairs with")
    parser.add_argument("--table", type=Path, help="print the rows of this results file")
    args = parser.parse_args(argv)
    if args.pool:
        print(pool(args.pool, args.reference))
        return 0
    if args.table:
        print_table(args.table)
        return 0
    unknown = [r for r in args.rows if r not in ROWS]
    if unknown:
        parser.error(f"unknown rows {unknown}; expected names from {list(ROWS)}")
    torch.set_num_threads(args.threads)

    task = _task_of(args.source, args.trust_code)
    sample = parse_changes(args.sample)
    starts = None
    if args.plans_only is not None:
        with h5py.File(args.plans_only, "r") as f:
            observations = torch.as_tensor(f["observations"][:], dtype=torch.float32)
        g = torch.Generator().manual_seed(args.seed)
        starts = observations[torch.randint(len(observations), (args.states,), generator=g)]
    simulator = make_simulator(task.kind, task.name)
    both = load_planner(args.source, "dadp-fi", beta_forward=1.0, beta_inverse=1.0).guide
    energies = {"forward": both.forward_energy, "inverse": both.inverse_energy}
    rows = json.loads(args.out.read_text())["rows"] if args.out.is_file() else []
    done = {r["name"] for r in rows}
    for name in tqdm(args.rows, desc="rows"):
        if name in done:
            continue
        variant, settings = ROWS[name]
        settings = dict(settings)
        if settings.get("max_variance") == "rule":
            settings["max_variance"] = _rule_variance(
                args.source, task, settings["beta_forward"], args.seed
            )
        if starts is not None:
            row = measure_plans(
                args.source,
                name,
                variant,
                {**sample, **settings},
                starts=starts,
                seed=args.seed,
                energies=energies,
                simulator=simulator,
                sample={},
            )
        else:
            row = measure(
                args.source,
                name,
                variant,
                {**sample, **settings},
                task=task,
                episodes=args.episodes,
                seed=args.seed,
                check=args.check_plans,
                energies=energies,
                simulator=simulator,
            )
        rows.append(row)
        payload = {
            "command": "python benchmarks/alignment_options.py " + " ".join(argv or sys.argv[1:]),
            "source": str(args.source),
            "episodes": args.episodes,
            "seed": args.seed,
            "threads": args.threads,
            "rows": rows,
        }
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps(payload, indent=1))
        os.replace(tmp, args.out)
        tqdm.write(table(rows[-1:]).splitlines()[-1])
    simulator.close()
    print(table(rows))
    return 0


def print_table(path: Path) -> None:
    """``python benchmarks/alignment_options.py --table OUT.json``: the stored rows as markdown."""
    print(table(json.loads(Path(path).read_text())["rows"]))


if __name__ == "__main__":
    raise SystemExit(main())
