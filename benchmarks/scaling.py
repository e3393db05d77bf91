"""The compute curve: every diffusion snapshot of a run measured with and without episodes.

    python benchmarks/scaling.py measure RUN --out H128-seed0.json [--validation-seed 100] \
        [--report-seed 0] [--episodes 50] [--validation-episodes 20] [--windows 256] [--rows ...]
    python benchmarks/scaling.py report H128-seed0.json H64-seed0.json --out scaling.md

``RUN`` is an ``examples/dadp/dadp.py`` run folder trained with ``diffusion.snapshots`` (the EMA
model kept at chosen update counts; ``sota-check/scaling.sh`` trains them). ``measure`` goes through
its snapshots in order and writes, for each, into ``--out`` (JSON, rewritten after every measurement,
so an interrupted call resumes where it stopped):

* **probes** (no episodes), on ``--windows`` windows of the training data and of held-out data (a
  dataset generated alike with another seed, ``--heldout-seed``), each planned by the unaligned
  planner with the training conditioning (the window's own s_0 and s_{H-1}, velocity included), the
  same windows and noise at every snapshot: the first planned step ‖p̂_1 − p_0‖ (raw units; the
  data's beside it), the mid-plan step length (transitions 1 … H−3) against the data's, the
  simulator check of those plans (sim E, its first transition), the slope of the planned s_1 on
  s_0 (normalized units, pooled over entries; the data's is about 1), and the denoiser's τ̂^0 at
  diffusion step 0 given the clean window (the identity it should reproduce): its squared error
  at index 1 and H−2, the entries next to the inpainted ones.
* **episodes**, on the validation seed (choices are made there) and on the reported seed (fixed in
  advance; the tables): every row of :data:`ROWS` through
  :func:`alignment_options.measure` (score, paired with ``diffuser``, success, time to the goal,
  the simulator check of the plans made).

``report`` builds the markdown table of one or more such files and a figure of the curves against
updates (log axis) beside it (``<out>.png``). ``seeds`` reads several training seeds' files of one
arm at one update count: every row against ``diffuser`` over the seeds and over all paired episodes,
with the project's claim rule (both beyond 2 s.e.) and the consistency target (sim E at least 50 %
below ``diffuser``'s at a score the claim rule does not call worse):

    python benchmarks/scaling.py seeds H128-seed0.json H128-seed1.json H128-seed2.json \
        --updates 32000 --out seeds.md
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tqdm import tqdm

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from alignment_options import measure  # noqa: E402

from torchrl_dadp import load_planner  # noqa: E402
from torchrl_dadp.checkpoints import snapshots_of  # noqa: E402
from torchrl_dadp.data import load_offline_dataset  # noqa: E402
from torchrl_dadp.data.generate import cached_dataset, dataset_from_config  # noqa: E402
from torchrl_dadp.envs import (  # noqa: E402
    MAZES,
    EvalTask,
    check_plans,
    check_trusted,
    make_simulator,
)
from torchrl_dadp.files import write_text_atomic  # noqa: E402
from torchrl_dadp.runtime import set_threads  # noqa: E402

# the own-action rules' replanning (docs/alignment.md): every 4 steps, warm-started from the shifted
# previous plan noised to a quarter of the N diffusion steps (7 of the main job's 32)
QUARTER = "quarter"
R4 = {"replan_every": 4, "warm_start": QUARTER}

# name: (variant, PlannerSpec changes); registered before any point was measured
ROWS = {
    "diffuser": ("diffuser", {}),  # the run's own execution: follow the planned path (PD)
    "dadp-f": ("dadp-f", {}),  # Eq. 19 at the run's beta_F
    "dadp-f-final": ("dadp-f-final", {}),  # the alignment option of the main job
    "diffuser/plan": ("diffuser", {"action_mode": "plan", **R4}),  # the plan's own actions
    "diffuser/inverse": ("diffuser", {"action_mode": "inverse", **R4}),  # a = M_i(s, ŝ_next)
    # goal-aware replanning: within D4RL's success radius (0.5) every plan holds at the goal
    "diffuser/plan-hold": ("diffuser", {"action_mode": "plan", "goal_hold": 0.5, **R4}),
    "diffuser/inverse-hold": ("diffuser", {"action_mode": "inverse", "goal_hold": 0.5, **R4}),
    # ... and the goal placed at ceil(distance / 0.03) (the agent's ~0.03 a step), held after it
    "diffuser/inverse-place": (
        "diffuser",
        {"action_mode": "inverse", "goal_hold": 0.5, "goal_speed": 0.03, **R4},
    ),
    # ... or the steps to go read from the previous plan: where it first came within the success
    # radius (0.5), less the agent's place on it
    "diffuser/inverse-arrive": (
        "diffuser",
        {"action_mode": "inverse", "goal_hold": 0.5, "goal_arrival": 0.5, **R4},
    ),
    # DADP-I at the run's beta_I: added after the 2k-32k points, for the card's shipping rule (the
    # pooled validation score of diffuser, dadp-f and dadp-i, docs/pretrained/maze2d-umaze.md)
    "dadp-i": ("dadp-i", {}),
    # inverse-place with the target read from the planned state nearest the agent (progress never
    # going back), not the step count: added after benchmarks/inverse_swap.py found the inverse rule's
    # targets behind the agent (docs/scaling.md), measured at 32k on the three training seeds
    "diffuser/inverse-place-nearest": (
        "diffuser",
        {
            "action_mode": "inverse",
            "inverse_index": "nearest",
            "goal_hold": 0.5,
            "goal_speed": 0.03,
            **R4,
        },
    ),
}


def row_settings(name: str, cfg) -> tuple[str, dict]:
    """``(variant, PlannerSpec changes)`` of the row ``name`` for a run of config ``cfg``: the
    warm start of a quarter of its diffusion steps made a step count."""
    variant, settings = ROWS[name]
    if settings.get("warm_start") == QUARTER:
        settings = {**settings, "warm_start": max(cfg.diffusion.num_steps // 4 - 1, 0)}
    return variant, settings


def heldout_dataset(cfg, seed: int) -> Path:
    """A dataset generated as the run's was (its env, size and cache) with another ``seed``."""
    return cached_dataset(
        cfg.env.kind, cfg.env.name, cache=Path(cfg.data.cache), steps=cfg.data.steps, seed=seed
    )


def run_config(run: Path, trust_code: bool = False):
    """The composed config of an app run folder (``.hydra/config.yaml``); one whose task would
    import a module it names is refused unless ``trust_code`` (``--trust-code``)."""
    path = run / ".hydra" / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found; expected an examples/dadp/dadp.py run folder")
    cfg = OmegaConf.load(path)
    env = (OmegaConf.select(cfg, "env.kind"), OmegaConf.select(cfg, "env.name"))
    check_trusted(*env, source=path, trust_code=trust_code)
    return cfg


def windows_of(cfg, path, count: int, seed: int):
    """``count`` windows (observation ``[M, H, obs]``, action ``[M, H, act]``) of the dataset at
    ``path``, cut as the run's training windows were (horizon, goal segmentation), drawn with
    ``seed``."""
    goal = MAZES[cfg.env.name].eval_goal if cfg.data.goal_segmentation else None
    rb = load_offline_dataset(
        path,
        horizon=cfg.data.horizon,
        pad=cfg.data.pad,
        maze2d_goal=goal,
        maze=cfg.env.name,
        maze2d_frame=cfg.data.get("frame", "auto"),
    )
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        batch = rb.sample(count)
    return batch["observation"].float(), batch["action"].float()


def _step_lengths(positions: torch.Tensor) -> torch.Tensor:
    """``‖p_{t+1} − p_t‖`` ``[M, H−1]``."""
    return (positions[:, 1:] - positions[:, :-1]).norm(dim=-1)


def probe(planner, simulator, obs, act, *, seed: int) -> dict:
    """The probes of one planner on windows ``(obs, act)`` (module docstring)."""
    layout, model = planner.layout, planner.proposal.model
    norm = planner.normalization
    torch.manual_seed(seed)
    with torch.no_grad():
        plans = planner.proposal(obs[:, 0], obs[:, -1])
    p_obs, _ = layout.unpack(plans)
    pos, data_pos = p_obs[..., :2], obs[..., :2]
    steps, data_steps = _step_lengths(pos), _step_lengths(data_pos)
    checked = check_plans(plans, simulator, layout, normalization=norm)
    s0 = norm.normalize("observation", obs[:, 0])
    s1_plan = norm.normalize("observation", p_obs[:, 1])
    s1_data = norm.normalize("observation", obs[:, 1])

    def slope(y):
        x = s0 - s0.mean(0)
        return float((x * (y - y.mean(0))).sum() / x.pow(2).sum())

    x0 = norm.normalize_plans(layout.pack(obs, act), layout)
    horizon = x0.shape[1]
    inpaint = layout.inpainting(
        horizon,
        observation=x0[:, 0, layout.observation_slice],
        goal=x0[:, -1, layout.observation_slice],
    )
    t = torch.zeros(x0.shape[0], dtype=torch.long)
    with torch.no_grad():
        x_t = inpaint.apply(model.process.q_sample(x0, t, torch.randn_like(x0)))
        x0_hat = model.process.predict_start(x_t, t, model(x_t, t))
    err = (x0_hat - x0).pow(2).sum(-1)  # [M, H], summed over the transition's entries
    mid = slice(1, horizon - 2)
    return {
        "first_step": float(steps[:, 0].mean()),
        "first_step_data": float(data_steps[:, 0].mean()),
        "mid_step": float(steps[:, mid].mean()),
        "mid_step_data": float(data_steps[:, mid].mean()),
        "mid_step_ratio": float(steps[:, mid].mean() / data_steps[:, mid].mean()),
        "sim_e": checked["sim_e_normalized"],
        "sim_e_first": checked["sim_e_first_normalized"],
        "sim_e_last": checked["sim_e_last_normalized"],
        "slope_s1_on_s0": slope(s1_plan),
        "slope_s1_on_s0_data": slope(s1_data),
        "x0_error_index1": float(err[:, 1].mean()),
        "x0_error_index_h2": float(err[:, horizon - 2].mean()),
        "windows": int(obs.shape[0]),
    }


def run_energies(run: Path) -> dict:
    """``{kind: DynamicsEnergy}`` of the run's two VAEs (the plan check's E^F, E^I)."""
    from torchrl_dadp.checkpoints import load_dynamics_checkpoint
    from torchrl_dadp.modules import DynamicsEnergy, TransitionLayout

    out = {}
    for kind in ("forward", "inverse"):
        vae, _, _ = load_dynamics_checkpoint(run / "checkpoints" / f"{kind}.pt", kind=kind)
        layout = TransitionLayout(vae.observation_dim, vae.action_dim)
        out[kind] = DynamicsEnergy(vae.eval(), layout)
    return out


def _write(path: Path, record: dict) -> None:
    write_text_atomic(path, json.dumps(record, indent=1) + "\n")


# the variants whose validation scores the card's shipping rule pools
CARD_VARIANTS = ("diffuser", "dadp-f", "dadp-i")


def measure_run(args) -> int:
    run = Path(args.run)
    cfg = run_config(run, args.trust_code)
    updates = args.updates or snapshots_of(run)
    if not updates:
        raise SystemExit(f"{run}: no snapshots (train it with diffusion.snapshots=[...])")
    unknown = [r for r in args.rows if r not in ROWS]
    if unknown:
        raise SystemExit(f"unknown rows {unknown}; expected names from {list(ROWS)}")
    for variant in sorted({ROWS[r][0] for r in args.rows}):  # a row the run cannot build: now
        load_planner(run, variant, snapshot=updates[0])
    out = Path(args.out)
    record = json.loads(out.read_text()) if out.is_file() else {}
    record.update(
        {
            "run": str(run),
            "horizon": int(cfg.data.horizon),
            "seed": int(cfg.seed),
            "validation_seed": args.validation_seed,
            "report_seed": args.report_seed,
        }
    )
    if args.label:
        record["label"] = args.label
    record.setdefault("points", {})
    task = EvalTask.from_config(cfg)
    simulator = make_simulator(cfg.env.kind, cfg.env.name)
    train_path = dataset_from_config(cfg, Path.cwd())
    heldout_path = heldout_dataset(cfg, args.heldout_seed)
    sets = {
        "train": windows_of(cfg, train_path, args.windows, args.probe_seed),
        "heldout": windows_of(cfg, heldout_path, args.windows, args.probe_seed),
    }
    record["data"] = {"train": str(train_path), "heldout": str(heldout_path)}
    energies = None
    jobs = [(u, "probes", None) for u in updates]
    for kind in ("report", "validation"):
        jobs += [(u, kind, name) for u in updates for name in args.rows]
    bar = tqdm(jobs, desc=f"scaling {run.name}", file=sys.stderr)
    for update, kind, name in bar:
        point = record["points"].setdefault(str(update), {})
        if kind == "probes":
            if "probes" in point:
                continue
            bar.set_postfix_str(f"{update} probes")
            planner = load_planner(run, "diffuser", snapshot=update)
            point["probes"] = {
                s: probe(planner, simulator, o, a, seed=args.probe_seed)
                for s, (o, a) in sets.items()
            }
        else:
            rows = point.setdefault(kind, {})
            if name in rows:
                continue
            episodes = args.episodes if kind == "report" else args.validation_episodes
            if episodes <= 0:
                continue
            bar.set_postfix_str(f"{update} {kind} {name}")
            if energies is None:  # E of the plans made under the run's VAEs
                energies = run_energies(run)
            variant, settings = row_settings(name, cfg)
            start = time.perf_counter()
            row = measure(
                run,
                name,
                variant,
                {**settings, "snapshot": update},
                task=task,
                episodes=episodes,
                seed=args.validation_seed if kind == "validation" else args.report_seed,
                check=args.check_plans,
                energies=energies,
                simulator=simulator,
            )
            row["wall_seconds"] = time.perf_counter() - start
            rows[name] = row
        record["machine_threads"] = torch.get_num_threads()
        _write(out, record)
    simulator.close()
    return 0


# ---------------------------------------------------------------------------
# report


def _paired(row, ref):
    d = [a - b for a, b in zip(row["scores"], ref["scores"])]
    m = sum(d) / len(d)
    se = (sum((x - m) ** 2 for x in d) / max(len(d) - 1, 1)) ** 0.5 / len(d) ** 0.5
    return m, se


def _pooled(rows) -> dict:
    """The card's variants' episode scores in one row, variant after variant (for ``_paired``)."""
    return {"scores": [s for name in CARD_VARIANTS for s in rows[name]["scores"]]}


def d4rl_constant_score(
    score: float, ours: str = "maze2d-umaze-pointmaze", d4rl: str = "maze2d-umaze-v1"
) -> float:
    """A score on our references as the score on D4RL's constants (the same episode return)."""
    from torchrl_dadp.scores import normalized_score, reference_score

    ref = reference_score(ours)
    episode_return = ref.min + score / 100 * (ref.max - ref.min)
    return float(normalized_score(d4rl, episode_return))


def report(paths, out: Path, kind: str = "report", against: int | None = None) -> str:
    runs = [json.loads(Path(p).read_text()) for p in paths]
    lines = []
    for run in runs:
        points = sorted(run["points"].items(), key=lambda kv: int(kv[0]))
        lines += [
            f"### H {run['horizon']}, training seed {run['seed']} ({run.get('label') or run['run']})",
            "",
            "Probes (no episodes; training windows / held-out windows):",
            "",
            "| updates | first step (data) | mid step / data's | sim E | sim E first | slope s_1 on s_0 "
            "| τ̂^0 error idx 1 / H−2 |",
            "|---|---|---|---|---|---|---|",
        ]
        for update, point in points:
            pr = point.get("probes")
            if pr is None:
                continue
            tr, ho = pr["train"], pr["heldout"]
            lines.append(
                f"| {int(update):,} | {tr['first_step']:.3f} / {ho['first_step']:.3f} "
                f"({tr['first_step_data']:.3f}) | {tr['mid_step_ratio']:.2f} / {ho['mid_step_ratio']:.2f} "
                f"| {tr['sim_e']:.3f} / {ho['sim_e']:.3f} | {tr['sim_e_first']:.3f} / {ho['sim_e_first']:.3f} "
                f"| {tr['slope_s1_on_s0']:.2f} / {ho['slope_s1_on_s0']:.2f} "
                f"| {tr['x0_error_index1']:.4f} / {tr['x0_error_index_h2']:.4f} |"
            )
        for which in ("report", "validation"):
            seed = run[f"{which}_seed"]
            have = [(u, p[which]) for u, p in points if p.get(which)]
            if not have:
                continue
            counts = sorted({len(r["scores"]) for _, rows in have for r in rows.values()})
            n = "/".join(map(str, counts))
            lines += [
                "",
                f"Episodes ({which}: eval.seed={seed}, {n} episodes; paired Δ to diffuser, same "
                "episodes and noise):",
                "",
                "| updates | row | score | D4RL constants | paired Δ | Δ goal-aware | success "
                "| time to goal | sim E | sim E first | s / plan |",
                "|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for update, rows in have:
                ref = rows.get("diffuser")
                for name, r in rows.items():
                    c = r["plan_check"]
                    paired = ""
                    if ref is not None and name != "diffuser":
                        m, se = _paired(r, ref)
                        paired = f"{m:+.1f} ± {se:.1f}"
                    aware = ""  # a goal-aware row against the same rule without it
                    plain = (
                        name.rsplit("-", 1)[0]
                        if name.endswith(("-hold", "-place", "-arrive"))
                        else None
                    )
                    if plain in rows:
                        m, se = _paired(r, rows[plain])
                        aware = f"{m:+.1f} ± {se:.1f}"
                    lines.append(
                        f"| {int(update):,} | {name} | {r['score_mean']:.1f} ± {r['score_se']:.1f} "
                        f"| {d4rl_constant_score(r['score_mean']):.1f} | {paired} | {aware} | {100 * c.get('success_rate', math.nan):.0f} % "
                        f"| {c.get('mean_time_to_goal', math.nan):.0f} | {c['sim_e_normalized']:.3f} "
                        f"| {c['sim_e_first_normalized']:.3f} | {r['seconds_per_plan']:.3f} |"
                    )
        if against is not None:  # every point's diffuser paired with one point's (a budget choice)
            lines += [
                "",
                f"`diffuser` paired with its {against:,}-update point (same episodes and noise):",
                "",
            ]
            for which in ("validation", "report"):
                ref = run["points"].get(str(against), {}).get(which, {}).get("diffuser")
                if ref is None:
                    continue
                cells = []
                for update, point in points:
                    row = point.get(which, {}).get("diffuser")
                    if row is not None and int(update) != against:
                        m, se = _paired(row, ref)
                        cells.append(f"{int(update):,}: {m:+.1f} ± {se:.1f}")
                lines.append(f"- {which}: " + "; ".join(cells))
            # the card's shipping rule (docs/pretrained/maze2d-umaze.md): the validation scores of
            # diffuser, dadp-f and dadp-i pooled, paired by variant and episode with that point's
            ref = run["points"].get(str(against), {}).get("validation", {})
            for update, point in points:
                rows = point.get("validation", {})
                if int(update) == against or not all(n in rows and n in ref for n in CARD_VARIANTS):
                    continue
                pooled = _pooled(rows)
                m, se = _paired(pooled, _pooled(ref))
                lines.append(
                    f"- validation, pooled {'/'.join(CARD_VARIANTS)} "
                    f"({len(pooled['scores'])} paired), "
                    f"{int(update):,} − {against:,}: {m:+.1f} ± {se:.1f}"
                    f" ({'ships' if m > se else 'does not ship'} by the card's rule: Δ > 1 s.e.)"
                )
        lines.append("")
    text = "\n".join(lines)
    write_text_atomic(out, text + "\n")
    plot(runs, out.with_suffix(".png"), kind)
    return text


def _seed_and_episode_diffs(rows, refs) -> tuple[list[float], list[float]]:
    """Each seed's mean paired difference ``rows − refs`` and every episode's (seed by seed)."""
    seed_diffs = [r["score_mean"] - b["score_mean"] for r, b in zip(rows, refs)]
    diffs = [x - y for r, b in zip(rows, refs) for x, y in zip(r["scores"], b["scores"])]
    return seed_diffs, diffs


def seeds_table(
    paths,
    updates: int,
    which: str = "report",
    reference: str = "diffuser",
    against: int | None = None,
) -> str:
    """Several training seeds of one arm at ``updates``: per row the mean ± s.e. over seeds of the
    seeds' scores, success and sim E, the paired difference to ``reference`` (each seed's, then
    over seeds; and over all paired episodes) with :func:`claim_verdict`, and sim E relative to
    ``reference``'s (per seed, then over seeds) with the consistency target's verdict: at least
    50 % below at a score the claim rule does not call worse. Then the probes over seeds; with
    ``against``, every row measured at both points on every seed paired with itself at
    ``against`` updates (what the updates between them bought), with the claim rule."""
    from torchrl_dadp.envs.statistics import claim_verdict, mean_se

    runs = [json.loads(Path(p).read_text()) for p in paths]
    if len({r["horizon"] for r in runs}) != 1 or len({r["seed"] for r in runs}) != len(runs):
        raise ValueError(
            f"{list(map(str, paths))}: expected one horizon and one file per training seed, got "
            f"horizons {[r['horizon'] for r in runs]} and seeds {[r['seed'] for r in runs]}"
        )
    points = []
    for path, run in zip(paths, runs):
        rows = run["points"].get(str(updates), {}).get(which)
        if not rows or reference not in rows:
            raise ValueError(f"{path}: no {which!r} episodes of {reference!r} at {updates} updates")
        points.append(rows)
    names = [n for n in points[0] if all(n in rows for rows in points)]
    episodes = sorted({len(rows[reference]["scores"]) for rows in points})
    lines = [
        f"H {runs[0]['horizon']}, {updates:,} updates, training seeds "
        f"{', '.join(str(r['seed']) for r in runs)} x {'/'.join(map(str, episodes))} {which} "
        f"episodes (eval.seed={runs[0][f'{which}_seed']}); paired Δ to {reference!r}",
        "",
        "| row | score | paired Δ (over seeds) | paired Δ (over episodes) | better / worse "
        "| verdict | success | sim E | Δ sim E | consistency target |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in names:
        per = [rows[name] for rows in points]
        refs = [rows[reference] for rows in points]
        score = mean_se([r["score_mean"] for r in per])
        seed_diffs, diffs = _seed_and_episode_diffs(per, refs)
        d_seed, d_ep = mean_se(seed_diffs), mean_se(diffs)
        success = mean_se([100 * r["plan_check"].get("success_rate", math.nan) for r in per])
        sim = mean_se([r["plan_check"]["sim_e_normalized"] for r in per])
        rel = mean_se(
            [
                r["plan_check"]["sim_e_normalized"] / b["plan_check"]["sim_e_normalized"] - 1
                for r, b in zip(per, refs)
            ]
        )
        verdict = target = ""
        if name != reference:
            verdict = claim_verdict(seed_diffs, diffs)
            consistent = rel[0] <= -0.5 and verdict in ("better", "no difference")
            target = "–" if verdict == "–" else "met" if consistent else "not met"
        lines.append(
            f"| {name} | {score[0]:.1f} ± {score[1]:.1f} | {d_seed[0]:+.1f} ± {d_seed[1]:.1f} "
            f"| {d_ep[0]:+.1f} ± {d_ep[1]:.1f} | {sum(d > 0 for d in diffs)} / "
            f"{sum(d < 0 for d in diffs)} | {verdict} | {success[0]:.0f} ± {success[1]:.0f} % "
            f"| {sim[0]:.3f} ± {sim[1]:.3f} | {100 * rel[0]:+.0f} ± {100 * rel[1]:.0f} % | {target} |"
        )
    if against is not None:
        earlier = [r["points"].get(str(against), {}).get(which, {}) for r in runs]
        both = [n for n in names if all(n in rows for rows in earlier)]
        lines += [
            "",
            f"{updates:,} − {against:,} updates, each row paired with itself (same episodes):",
            "",
            "| row | per seed | over seeds | over episodes | verdict |",
            "|---|---|---|---|---|",
        ]
        for name in both:
            seed_diffs, diffs = _seed_and_episode_diffs(
                [rows[name] for rows in points], [rows[name] for rows in earlier]
            )
            (m, se), (me, see) = mean_se(seed_diffs), mean_se(diffs)
            per_seed = ", ".join(f"{d:+.1f}" for d in seed_diffs)
            lines.append(
                f"| {name} | {per_seed} | {m:+.1f} ± {se:.1f} | {me:+.1f} ± {see:.1f} "
                f"| {claim_verdict(seed_diffs, diffs)} |"
            )
    probes = [r["points"][str(updates)].get("probes") for r in runs]
    if all(probes):
        lines += ["", "Probes over the seeds (training windows; mean ± s.e.):", ""]
        for key, label in (
            ("first_step", "first planned step"),
            ("mid_step_ratio", "mid-plan step / data's"),
            ("sim_e", "sim E of the probe plans"),
        ):
            m, se = mean_se([pr["train"][key] for pr in probes])
            lines.append(f"- {label}: {m:.3f} ± {se:.3f}")
    return "\n".join(lines)


def plot(runs, path: Path, kind: str = "report") -> None:
    """Four panels against updates (log axis): first planned step, mid-plan step / data's,
    score per row, sim E of the follow rows' plans."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    palette = [f"C{k}" for k in range(10)] + ["black", "darkgoldenrod", "teal"]
    colors = {name: palette[k % len(palette)] for k, name in enumerate(ROWS)}  # in every arm
    arm_styles = ("-", "--", "-.", ":")
    for arm, run in enumerate(runs):
        points = sorted(run["points"].items(), key=lambda kv: int(kv[0]))
        tag = run.get("label") or f"H{run['horizon']} s{run['seed']}"
        line = arm_styles[arm % len(arm_styles)]
        xs = [int(u) for u, p in points if "probes" in p]
        for s, marker in (("train", "o"), ("heldout", "x")):
            fs = [p["probes"][s]["first_step"] for _, p in points if "probes" in p]
            ms = [p["probes"][s]["mid_step_ratio"] for _, p in points if "probes" in p]
            color = f"C{arm % 10}"
            axes[0].plot(xs, fs, line, color=color, marker=marker, label=f"{tag} {s}")
            axes[1].plot(xs, ms, line, color=color, marker=marker, label=f"{tag} {s}")
        if xs:
            data = points[0][1]["probes"]["train"]["first_step_data"]
            axes[0].axhline(data, color="gray", lw=0.8)
        names = sorted({n for _, p in points for n in p.get(kind, {})}, key=list(ROWS).index)
        for name in names:
            ux = [(int(u), p[kind][name]) for u, p in points if name in p.get(kind, {})]
            axes[2].errorbar(
                [u for u, _ in ux],
                [r["score_mean"] for _, r in ux],
                yerr=[r["score_se"] for _, r in ux],
                fmt=line,
                color=colors[name],
                marker="o",
                capsize=2,
                label=f"{tag} {name}",
            )
            axes[3].plot(
                [u for u, _ in ux],
                [r["plan_check"]["sim_e_normalized"] for _, r in ux],
                line,
                color=colors[name],
                marker="o",
                label=f"{tag} {name}",
            )
    titles = (
        "first planned step ‖p̂1 − p0‖ (gray: data)",
        "mid-plan step / data's",
        f"score ({kind} episodes)",
        "sim E of the plans made",
    )
    ticks = sorted({int(u) for run in runs for u in run["points"]})
    for ax, title in zip(axes, titles):
        ax.set_xscale("log")
        ax.set_xticks(ticks, [f"{u / 1000:g}k" for u in ticks])
        ax.minorticks_off()
        ax.set_xlabel("diffusion updates")
        ax.set_title(title, fontsize=9)
    axes[1].axhline(1.0, color="gray", lw=0.8)
    axes[2].legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2)
    axes[0].legend(fontsize=6)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("measure", help="measure every snapshot of a run")
    m.add_argument("run", help="an examples/dadp/dadp.py run folder with diffusion snapshots")
    m.add_argument("--out", required=True, help="the JSON results (resumed when it exists)")
    m.add_argument("--updates", type=int, nargs="*", help="snapshots to measure (default: all)")
    m.add_argument("--rows", nargs="*", default=list(ROWS), help=f"from {list(ROWS)}")
    m.add_argument("--validation-seed", type=int, default=100)
    m.add_argument("--report-seed", type=int, default=0)
    m.add_argument("--episodes", type=int, default=50, help="reported episodes per row")
    m.add_argument("--validation-episodes", type=int, default=20)
    m.add_argument("--windows", type=int, default=256, help="windows per probe set")
    m.add_argument("--probe-seed", type=int, default=0, help="the probes' windows and noise")
    m.add_argument("--heldout-seed", type=int, default=1, help="the held-out dataset's seed")
    m.add_argument("--check-plans", type=int, default=60, help="plans replayed per row")
    m.add_argument("--threads", type=int, default=2)
    m.add_argument(
        "--trust-code", action="store_true", help="let the run's task import what it names"
    )
    m.add_argument(
        "--label", help="the run's name in the tables and the figure (default: H<h> s<seed>)"
    )
    r = sub.add_parser("report", help="the table and figure of measured runs")
    r.add_argument("results", nargs="+")
    r.add_argument("--out", required=True, type=Path)
    r.add_argument("--episodes", default="report", choices=("report", "validation"))
    r.add_argument("--against", type=int, help="pair every point's diffuser with this point's")
    sd = sub.add_parser("seeds", help="several training seeds of one arm at one update count")
    sd.add_argument("results", nargs="+", help="one measured JSON per training seed")
    sd.add_argument("--updates", type=int, required=True, help="the snapshot compared")
    sd.add_argument("--episodes", default="report", choices=("report", "validation"))
    sd.add_argument("--out", type=Path, help="also write the table here (markdown)")
    sd.add_argument("--against", type=int, help="also pair every row with itself at this point")
    args = parser.parse_args(argv)
    if args.command == "seeds":
        text = seeds_table(args.results, args.updates, args.episodes, against=args.against)
        if args.out is not None:
            write_text_atomic(args.out, text + "\n")
        print(text)
        return 0
    if args.command == "report":
        print(report(args.results, args.out, args.episodes, args.against))
        return 0
    set_threads(args.threads)  # and TorchRL's pool default: the batched evaluations keep it
    return measure_run(args)


if __name__ == "__main__":
    sys.exit(main())
