"""Why the inverse rule fails on some training seeds: every run's plans executed by every run's M_i.

    python benchmarks/inverse_swap.py RUN_0 RUN_1 [RUN_2 ...] --updates 32000 --out swap.json \
        [--md swap.md] [--row diffuser/inverse-place] [--episodes 20] [--seed 100] [--windows 128]

The runs are training seeds of one recipe (``sota-check/scaling.sh``: one dataset, one horizon),
each with its diffusion snapshot at ``--updates``. The inverse rule executes a plan by
``a_t = M_i(s_t, ŝ_{t+1})``; when it fails on one seed and works on another, either that seed's
inverse VAE M_i or its plans are at fault. This script separates the two:

* **M_i on data** (no episodes): on held-out transitions ``(s_t, a_t, s_{t+1})`` (the dataset of
  ``--heldout-seed``, which no run trained on), each run's M_i (with its own normalization): the
  action error ``‖M_i(s_t, s_{t+1}) − a_t‖`` and the reach error ``‖f(s_t, â_t) − s_{t+1}‖`` of
  its action under the true dynamics ``f`` (the simulator), positions in maze units.
* **M_i on plans** (no episodes): every run's plans of the same training windows (the training
  conditioning, as ``scaling.py``'s probes), and for every M_i the reach error on the planned
  transitions ``ŝ_t → ŝ_{t+1}``, beside the plan's own action's.
* **Episodes**: the own-action row ``--row`` (one of ``scaling.ROWS``) for every pair (plans of run
  i, M_i of run j) on ``--episodes`` episodes of ``--seed`` (the same episodes and noise in every
  pair): the diagonal is the row as ``scaling.py measure`` gives it; plans that fail with their own
  M_i and work with another run's point at the VAE, plans that fail with every M_i at the plans.
  How the episodes went (:func:`episode_ends`): reached or not, the steps spent touching a wall,
  the first planned step of the plans made in them, and how far the rule's target is from the
  agent.

The JSON is rewritten after every measurement, so an interrupted call resumes where it stopped.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from scaling import ROWS, heldout_dataset, row_settings, run_config, windows_of  # noqa: E402

from torchrl_dadp import load_planner  # noqa: E402
from torchrl_dadp.data.generate import dataset_from_config  # noqa: E402
from torchrl_dadp.envs import EvalTask, make_simulator  # noqa: E402
from torchrl_dadp.envs.evaluation import evaluate_batched  # noqa: E402
from torchrl_dadp.files import write_text_atomic  # noqa: E402
from torchrl_dadp.mazes import maze_spec  # noqa: E402
from torchrl_dadp.runtime import set_threads  # noqa: E402


def check_runs(runs: list[Path], trust_code: bool = False) -> list:
    """The runs' configs; refuse fewer than two runs, or runs of another horizon or dataset."""
    if len(runs) < 2:
        raise SystemExit(f"expected two or more run folders, got {[str(r) for r in runs]}")
    cfgs = [run_config(r, trust_code) for r in runs]
    for key in ("data.horizon", "data.seed", "data.steps", "env.name"):
        values = {str(r): _get(c, key) for r, c in zip(runs, cfgs)}
        if len(set(values.values())) > 1:
            raise SystemExit(f"the runs differ in {key}: {values}; expected one recipe's seeds")
    return cfgs


def _get(cfg, dotted: str):
    for part in dotted.split("."):
        cfg = cfg[part]
    return cfg


def reach_error(simulator, states, actions, targets) -> np.ndarray:
    """``‖f(s, a) − s'‖`` of the positions, ``[n]``: each state ``[n, obs]`` stepped once by the
    true dynamics ``f`` under its action ``[n, act]``, against its target ``[n, obs]`` (raw)."""
    states, actions, targets = (np.asarray(x, np.float64) for x in (states, actions, targets))
    reached = np.stack([simulator.step(s, a) for s, a in zip(states, actions)])
    return np.linalg.norm(reached[:, :2] - targets[:, :2], axis=-1)


def inverse_actions(rule, states, next_states) -> torch.Tensor:
    """The inverse rule's action between raw ``states`` and ``next_states`` (both ``[n, obs]``),
    with the rule's own normalization and the env's bounds ``[-1, 1]``."""
    norm = rule.normalization
    with torch.no_grad():
        action = rule.inverse_vae.predict(
            norm.normalize("observation", states), norm.normalize("observation", next_states)
        )
    return norm.denormalize("action", action).clamp(-1.0, 1.0)


# a position within CONTACT of a wall along an axis touches it (the ball's radius is 0.1)
CONTACT = 0.15
# the grid of maze_distance (maze units): an 8-neighbour grid overestimates by at most 8 %
GRID = 0.05


def maze_distance(spec, goal, grid: float = GRID):
    """The distance to ``goal`` through the maze's free space (Dijkstra on a grid of ``grid``
    spacing, 8 neighbours, a move allowed when both ends are free): a function of positions
    ``[n, 2]`` that reads the nearest grid point (``inf`` inside a wall)."""
    import heapq

    rows, cols = spec.shape
    xs = np.arange(-cols / 2 + grid / 2, cols / 2, grid)
    ys = np.arange(-rows / 2 + grid / 2, rows / 2, grid)
    free = ~spec.in_wall(np.stack(np.meshgrid(xs, ys, indexing="ij"), -1))
    dist = np.full(free.shape, np.inf)
    start = (int(np.abs(xs - goal[0]).argmin()), int(np.abs(ys - goal[1]).argmin()))
    dist[start] = 0.0
    heap = [(0.0, start)]
    moves = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    while heap:
        d, (i, j) = heapq.heappop(heap)
        if d > dist[i, j]:
            continue
        for dx, dy in moves:
            a, b = i + dx, j + dy
            if 0 <= a < len(xs) and 0 <= b < len(ys) and free[a, b]:
                nd = d + grid * (dx * dx + dy * dy) ** 0.5
                if nd < dist[a, b]:
                    dist[a, b] = nd
                    heapq.heappush(heap, (nd, (a, b)))

    def lookup(positions) -> np.ndarray:
        p = np.asarray(positions, np.float64)
        i = np.clip(np.rint((p[..., 0] - xs[0]) / grid).astype(int), 0, len(xs) - 1)
        j = np.clip(np.rint((p[..., 1] - ys[0]) / grid).astype(int), 0, len(ys) - 1)
        return np.where(spec.in_wall(p), np.inf, dist[i, j])

    return lookup


def episode_ends(rollout, spec, layout) -> dict:
    """How a batched evaluation's episodes went (``evaluate_batched``'s rollout; ``layout``: the
    plans' :class:`~torchrl_dadp.modules.TransitionLayout`): per episode whether it reached the
    goal, its last distance to the goal and its last position; over all steps of all episodes the
    share spent touching a wall, the first planned step ``‖p̂_1 − p̂_0‖`` of the plans made there
    (the probes' first planned step, in the states the rule visits), and the target gap: how far
    the state the rule steers to (the planned state after the current plan step) is from the
    agent, and the share of steps where that target is farther from the goal through the maze
    (:func:`maze_distance`) than the agent: the rule steering away from the goal."""
    mask = rollout.get(("collector", "mask"))
    nudges = np.array([[CONTACT, 0.0], [-CONTACT, 0.0], [0.0, CONTACT], [0.0, -CONTACT]])
    out = {"success": [], "final_distance": [], "end": []}
    contact, first, gap, backward = [], [], [], []
    distances = {}
    for e in range(mask.shape[0]):
        m = mask[e]
        seen = rollout.get("observation")[e][m][:, :2].double()
        pos = rollout.get(("next", "observation"))[e][m][:, :2].double().numpy()
        goal = rollout.get("desired_goal")[e][m][-1, :2].double().numpy()
        out["success"].append(bool(rollout.get(("next", "success"))[e][m].any()))
        out["final_distance"].append(float(np.linalg.norm(pos[-1] - goal)))
        out["end"].append([round(float(x), 4) for x in pos[-1]])
        contact += spec.in_wall(seen.numpy()[:, None] + nudges).any(-1).tolist()
        planned, _ = layout.unpack(rollout.get(("planner", "trajectory"))[e][m].double())
        step = rollout.get(("planner", "step"))[e][m].reshape(-1).long()
        made = step == 0
        first += (planned[made, 1, :2] - planned[made, 0, :2]).norm(dim=-1).tolist()
        k = (step + 1).clamp_max(planned.shape[-2] - 1)
        target = planned[torch.arange(len(k)), k, :2]
        gap += (target - seen).norm(dim=-1).tolist()
        key = tuple(np.round(goal, 6))
        if key not in distances:
            distances[key] = maze_distance(spec, goal)
        to_goal = distances[key]
        backward += (to_goal(target.numpy()) > to_goal(seen.numpy())).tolist()
    n = len(out["success"])
    out["success_share"] = sum(out["success"]) / n
    out["wall_contact"] = sum(contact) / len(contact)
    out["first_step"] = sum(first) / len(first)
    out["target_gap"] = sum(gap) / len(gap)
    out["target_backward"] = sum(backward) / len(backward)
    out["plans_made"] = len(first)
    return out


def _pairs(obs: torch.Tensor, act: torch.Tensor):
    """Windows ``[M, H, ·]`` as transitions: ``(s_t, a_t, s_{t+1})`` of ``t = 0 … H−2``."""
    flat = lambda x: x.reshape(-1, x.shape[-1])  # noqa: E731
    return flat(obs[:, :-1]), flat(act[:, :-1]), flat(obs[:, 1:])


def measure_swap(args) -> int:
    runs = [Path(r) for r in args.runs]
    cfgs = check_runs(runs, args.trust_code)
    names = [str(r) for r in runs]
    variant, _ = ROWS[args.row]
    out = Path(args.out)
    record = json.loads(out.read_text()) if out.is_file() else {}
    if record and record.get("runs") != names:
        raise SystemExit(f"{out}: holds the runs {record.get('runs')}, not {names}")
    record.update({"runs": names, "updates": args.updates, "row": args.row, "seed": args.seed})
    record.update({"threads": torch.get_num_threads(), "episodes": args.episodes})
    for key in ("data", "plans", "swap"):
        record.setdefault(key, {})
    cfg = cfgs[0]
    simulator = make_simulator(cfg.env.kind, cfg.env.name)
    spec = maze_spec(cfg.env.name)
    task = EvalTask.from_config(cfg)
    action_spec = task.make_env(None).action_spec
    settings = [row_settings(args.row, c) for c in cfgs]
    planners = [
        load_planner(r, variant, action_spec=action_spec, snapshot=args.updates, **s)
        for r, (_, s) in zip(runs, settings)
    ]
    rules = [p.action_rule for p in planners]
    plain = [load_planner(r, "diffuser", snapshot=args.updates) for r in runs]  # the probes'
    heldout = heldout_dataset(cfg, args.heldout_seed)
    s, a, s1 = _pairs(*windows_of(cfg, heldout, args.windows, args.probe_seed))
    steps = np.linalg.norm((s1 - s)[:, :2].numpy(), axis=-1)
    record["data_step"] = float(steps.mean())
    jobs = [("data", j, None) for j in range(len(runs))]
    jobs += [("plans", i, None) for i in range(len(runs))]
    jobs += [("swap", i, j) for i in range(len(runs)) for j in range(len(runs))]
    train_windows = windows_of(cfg, dataset_from_config(cfg, Path.cwd()), args.windows, 0)
    for kind, i, j in tqdm(jobs, desc="inverse swap", file=sys.stderr):
        key = str(i) if j is None else f"{i}-{j}"
        if key in record[kind]:
            continue
        if kind == "data":
            action = inverse_actions(rules[i], s, s1)
            record[kind][key] = {
                "action_error": float((action - a).norm(dim=-1).mean()),
                "reach_error": float(reach_error(simulator, s, action, s1).mean()),
                "data_reach_error": float(reach_error(simulator, s, a, s1).mean()),
            }
        elif kind == "plans":
            obs, _ = train_windows
            torch.manual_seed(args.probe_seed)
            with torch.no_grad():
                plans = plain[i].proposal(obs[:, 0], obs[:, -1])
            p_obs, p_act = plain[i].layout.unpack(plans)
            ps, pa, ps1 = _pairs(p_obs, p_act)
            entry = {"own_action": float(reach_error(simulator, ps, pa.clamp(-1, 1), ps1).mean())}
            for j, rule in enumerate(rules):
                action = inverse_actions(rule, ps, ps1)
                entry[f"inverse_{j}"] = float(reach_error(simulator, ps, action, ps1).mean())
            entry["plan_step"] = float(np.linalg.norm((ps1 - ps)[:, :2].numpy(), axis=-1).mean())
            record[kind][key] = entry
        else:
            if args.episodes <= 0:
                continue
            start = time.perf_counter()
            planner = planners[i]
            planner.action_rule = rules[j]  # run i's plans executed by run j's M_i
            torch.manual_seed(args.seed)  # common random numbers, as scaling.py's rows
            summary, rollout = evaluate_batched(
                functools.partial(task.make_env, None),
                planner,
                num_episodes=args.episodes,
                max_steps=task.max_steps,
                score_name=task.score_name,
                seed=args.seed,
            )
            planner.action_rule = rules[i]
            set_threads(args.threads)  # SerialEnv.close() raises torch's threads
            row = {k: summary[k] for k in ("score_mean", "score_se", "scores")}
            row.update(episode_ends(rollout, spec, planner.layout))
            row["wall_seconds"] = time.perf_counter() - start
            record[kind][key] = row
        write_text_atomic(out, json.dumps(record, indent=1) + "\n")
    simulator.close()
    text = table(record)
    if args.md is not None:
        write_text_atomic(Path(args.md), text + "\n")
    print(text)
    return 0


def table(record: dict) -> str:
    """The markdown of a measured record: M_i on data, on every run's plans, and the episodes'
    swap matrix (score ± s.e., success)."""
    n = len(record["runs"])
    label = [f"run {k}" for k in range(n)]
    lines = [
        f"Runs: {', '.join(f'{lab} = `{r}`' for lab, r in zip(label, record['runs']))}; "
        f"snapshot {record['updates']:,}, row `{record['row']}`.",
        "",
    ]
    lines += [
        f"M_i on held-out data (data's step {record['data_step']:.4f}):",
        "",
        "| M_i of | action error | reach error | the data's own action |",
        "|---|---|---|---|",
    ]
    for j in range(n):
        d = record["data"].get(str(j))
        if d:
            lines.append(
                f"| {label[j]} | {d['action_error']:.4f} | {d['reach_error']:.5f} "
                f"| {d['data_reach_error']:.5f} |"
            )
    head = " | ".join(f"M_i of {lab}" for lab in label)
    lines += [
        "",
        "Reach error on each run's planned transitions:",
        "",
        f"| plans of | planned step | own action | {head} |",
        "|" + "---|" * (n + 3),
    ]
    for i in range(n):
        p = record["plans"].get(str(i))
        if p:
            cells = " | ".join(f"{p[f'inverse_{j}']:.4f}" for j in range(n))
            lines.append(f"| {label[i]} | {p['plan_step']:.4f} | {p['own_action']:.4f} | {cells} |")
    lines += [
        "",
        f"`{record['row']}` on {record['episodes']} episodes of seed {record['seed']} "
        "(score ± s.e., episodes that reach the goal):",
        "",
        *_matrix(record, label, lambda r: f"{r['score_mean']:.1f} ± {r['score_se']:.1f} "
                 f"({100 * r['success_share']:.0f} %)"),
        "",
        "The same episodes, every step: the share touching a wall, the first planned step of the "
        "plans made and the target gap (the planned state the rule steers to, from the agent; "
        "both against the data's step above), and the share of steps whose target is farther "
        "from the goal through the maze than the agent:",
        "",
        *_matrix(record, label, lambda r: f"{100 * r['wall_contact']:.0f} % / "
                 f"{r['first_step']:.3f} / {r['target_gap']:.3f} / "
                 f"{100 * r['target_backward']:.0f} %"),
    ]  # fmt: skip
    return "\n".join(lines)


def _matrix(record: dict, label: list[str], cell) -> list[str]:
    """The markdown rows of the swap matrix: plans of run i (rows) by M_i of run j (columns),
    ``cell(row)`` of each measured pair, "–" where a pair is not measured yet."""
    lines = [f"| plans of | {' | '.join(f'M_i of {lab}' for lab in label)} |"]
    lines.append("|" + "---|" * (len(label) + 1))
    for i in range(len(label)):
        cells = [record["swap"].get(f"{i}-{j}") for j in range(len(label))]
        cells = ["–" if r is None else cell(r) for r in cells]
        lines.append(f"| {label[i]} | {' | '.join(cells)} |")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders of one recipe, one per training seed")
    parser.add_argument("--updates", type=int, required=True, help="the diffusion snapshot")
    parser.add_argument("--out", required=True, help="the JSON results (resumed when it exists)")
    parser.add_argument("--md", help="also write the tables here (markdown)")
    parser.add_argument("--row", default="diffuser/inverse-place", help="an own-action row")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per pair (0: none)")
    parser.add_argument("--seed", type=int, default=100, help="the episodes' seed (validation)")
    parser.add_argument("--windows", type=int, default=128, help="windows of data and of plans")
    parser.add_argument("--probe-seed", type=int, default=0, help="the windows' draw and noise")
    parser.add_argument("--heldout-seed", type=int, default=1, help="the held-out dataset's seed")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--trust-code", action="store_true", help="let the runs' tasks import what they name"
    )
    args = parser.parse_args(argv)
    if args.row not in ROWS:
        raise SystemExit(f"unknown row {args.row!r}; expected a name from {list(ROWS)}")
    if "action_mode" not in ROWS[args.row][1]:
        raise SystemExit(f"row {args.row!r} has no action_mode: expected an own-action row")
    set_threads(args.threads)
    return measure_swap(args)


if __name__ == "__main__":
    sys.exit(main())
