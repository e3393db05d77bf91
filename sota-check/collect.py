"""Collect sota-check runs into markdown tables beside the paper's numbers.

    python sota-check/collect.py table1 RUNS_DIR OUT.md      # Maze2D / Multi2D (Table 1 + Fig. 4)
    python sota-check/collect.py table2 RUNS_DIR OUT.md      # MuJoCo (Table 2)
    python sota-check/collect.py table3 RUNS_DIR OUT.md      # ablation (Table 3)
    python sota-check/collect.py sweep RUNS_DIR OUT.md       # Fig. 5 / Fig. 6 (tagged results, + PNG)
    python sota-check/collect.py curve RUNS_DIR OUT.md       # score vs diffusion updates (+ PNG)
    python sota-check/collect.py seeds RUNS_DIR OUT.md       # the ablation seed by seed, paired
    python sota-check/collect.py timeline RUNS_DIR OUT.md    # when each job waited and ran (+ PNG)

RUNS_DIR holds ``<task>/seed<k>/results*.json`` written by ``examples/dadp/dadp.py`` and
``<task>/<algo>/seed<k>/results.json`` written by ``examples/baselines/offline.py``: the layout of
the apps' sweeps (``-m ... hydra.sweep.dir=RUNS_DIR``, one folder per job), on any launcher. Seeds
are pooled: the table reports the mean over seeds of each seed's mean score, ± the standard error
over seeds (over episodes when there is one seed). Missing runs are shown as "—".

A job that started (Hydra recorded it: ``.hydra/``) but wrote no results failed or is still
running; a Slurm / submitit job that never finished left its logs in ``.submitit/<job id>/``.
Each is named with its log under "Jobs without results", on stderr and at the end of the table,
and the table is written for the rest. Where the jobs recorded their machine (``results.json``'s
``machine``), the tables end with the machines and stacks they ran on ("Ran on: ...").
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from torchrl_dadp.envs import claim_verdict, mean_se

# Paper Table 1 (normalized scores; D4RL constants on D4RL's Maze2D).
PAPER_T1 = {
    "maze2d-umaze": {
        "BCQ": 12.8,
        "CQL": 5.7,
        "IQL": 47.4,
        "Diffuser": 113.9,
        "DADP-F": 130.2,
        "DADP-I": 131.5,
    },
    "maze2d-medium": {
        "BCQ": 8.3,
        "CQL": 5.0,
        "IQL": 34.9,
        "Diffuser": 121.5,
        "DADP-F": 135.4,
        "DADP-I": 136.8,
    },
    "maze2d-large": {
        "BCQ": 6.2,
        "CQL": 12.5,
        "IQL": 58.6,
        "Diffuser": 123.0,
        "DADP-F": 147.7,
        "DADP-I": 144.2,
    },
    "multi2d-umaze": {"IQL": 24.8, "Diffuser": 128.9, "DADP-F": 136.8, "DADP-I": 137.0},
    "multi2d-medium": {"IQL": 12.1, "Diffuser": 127.2, "DADP-F": 139.7, "DADP-I": 142.1},
    "multi2d-large": {"IQL": 13.9, "Diffuser": 132.1, "DADP-F": 156.1, "DADP-I": 158.7},
}
# Paper Table 2 / Table 3 (D4RL-normalized; Diffuser = DADP w/o alignment in Table 3).
PAPER_T2 = {
    "halfcheetah-medium-expert": {
        "CQL": 91.6,
        "IQL": 86.7,
        "Diffuser": 88.9,
        "DADP-F": 89.6,
        "DADP-I": 92.3,
    },
    "hopper-medium-expert": {
        "CQL": 105.4,
        "IQL": 91.5,
        "Diffuser": 103.3,
        "DADP-F": 104.4,
        "DADP-I": 108.1,
    },
    "walker2d-medium-expert": {
        "CQL": 108.8,
        "IQL": 109.6,
        "Diffuser": 106.9,
        "DADP-F": 107.6,
        "DADP-I": 108.0,
    },
    "halfcheetah-medium": {
        "CQL": 44.0,
        "IQL": 47.4,
        "Diffuser": 42.8,
        "DADP-F": 44.9,
        "DADP-I": 43.9,
    },
    "hopper-medium": {"CQL": 58.5, "IQL": 66.3, "Diffuser": 74.3, "DADP-F": 77.3, "DADP-I": 96.2},
    "walker2d-medium": {"CQL": 72.5, "IQL": 78.3, "Diffuser": 79.6, "DADP-F": 81.8, "DADP-I": 80.5},
    "halfcheetah-medium-replay": {
        "CQL": 45.5,
        "IQL": 44.2,
        "Diffuser": 37.7,
        "DADP-F": 38.7,
        "DADP-I": 38.8,
    },
    "hopper-medium-replay": {
        "CQL": 95.0,
        "IQL": 94.7,
        "Diffuser": 93.6,
        "DADP-F": 95.2,
        "DADP-I": 95.6,
    },
    "walker2d-medium-replay": {
        "CQL": 77.2,
        "IQL": 73.9,
        "Diffuser": 70.6,
        "DADP-F": 77.9,
        "DADP-I": 71.9,
    },
}
VARIANTS = {"diffuser": "Diffuser", "dadp-f": "DADP-F", "dadp-i": "DADP-I"}
BASELINES = {
    "iql": "IQL",
    "cql": "CQL",
    "td3bc": "TD3+BC",
    "bc": "BC",
    "diffusion_bc": "Diffusion policy (TorchRL's DiffusionActor)",
    "fql": "FQL",
    "mppi": "MPPI",
    "cem": "CEM",
}


def _load(path: Path) -> dict:
    return json.loads(path.read_text())


# what each app writes when a job ends well (Hydra's job name -> the file, per evaluation tag)
DONE = {
    "dadp": lambda tag: f"results_{tag}.json" if tag else "results.json",
    "offline": lambda tag: "results.json",
    "train_dynamics": lambda tag: "table4.md",
}


def _last_error(log: Path) -> str:
    lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    for line in reversed(lines):
        if "error" in line.lower() or "Traceback" in line:
            return line[:300]
    return lines[-1][:300] if lines else "(empty log)"


def unfinished_jobs(runs: Path) -> list[str]:
    """One line per job of ``runs`` without its results: the job's folder, its log and the last
    error line there; and per submitit job that did not finish, its log."""
    import yaml

    out = []
    for record in sorted(runs.rglob(".hydra/**/hydra.yaml")):
        meta = record.parent
        folder = next(p for p in (meta, *meta.parents) if p.name == ".hydra").parent
        tag = "" if meta.name == ".hydra" else meta.relative_to(folder / ".hydra").as_posix()
        name = yaml.safe_load(record.read_text())["hydra"]["job"]["name"]
        done = DONE.get(name)
        if done is None or (folder / done(tag)).exists():
            continue
        log = folder / f"{name}.log"
        where = folder.relative_to(runs).as_posix() + (f" (eval.tag={tag})" if tag else "")
        if log.exists():
            out.append(f"{where}: no {done(tag)}; log {log}: {_last_error(log)}")
        else:
            out.append(f"{where}: no {done(tag)} and no log")
    for job in sorted(p for p in runs.glob(".submitit/*") if p.is_dir()):
        if any(job.glob("*_result.pkl")) or not any(job.glob("*_log.*")):
            continue  # ended (its job folder tells how), or never submitted
        log = next(iter(sorted(job.glob("*_log.err"))), None) or next(iter(job.glob("*_log.out")))
        out.append(f"submitit job {job.name}: did not finish; log {log}: {_last_error(log)}")
    return out


def _pool(means: list[float], ses: list[float]) -> str:
    if not means:
        return "—"
    m, se = mean_se(means)
    if len(means) == 1:
        se = ses[0]
    if math.isnan(se):
        return f"{m:.1f}"
    return f"{m:.1f} ± {se:.1f}" + (f" ({len(means)} seeds)" if len(means) > 1 else "")


def dadp_scores(runs: Path, task: str, tag: str = "", key: str = "score_mean") -> dict[str, str]:
    """``{variant label: "mean ± s.e."}`` pooled over ``<task>/seed*/results[_tag].json``."""
    name = f"results_{tag}.json" if tag else "results.json"
    files = sorted((runs / task).glob(f"seed*/{name}"))
    out = {}
    for variant, label in VARIANTS.items():
        means, ses = [], []
        for f in files:
            v = _load(f)["variants"].get(variant)
            if v is not None:
                means.append(v[key])
                ses.append(v["score_se"] if key == "score_mean" else float("nan"))
        out[label] = _pool(means, ses)
    return out


def baseline_scores(runs: Path, task: str, key: str = "score_mean") -> dict[str, str]:
    """``{algorithm label: "mean ± s.e."}`` pooled over ``<task>/<algo>/seed*/results.json`` (or one
    ``<task>/<algo>/results.json``)."""
    out = {}
    for algo, label in BASELINES.items():
        files = sorted((runs / task / algo).glob("seed*/results.json"))
        files = files or [f for f in [runs / task / algo / "results.json"] if f.exists()]
        if files:
            records = [_load(f) for f in files]
            ses = [r["score_se"] if key == "score_mean" else float("nan") for r in records]
            out[label] = _pool([r[key] for r in records], ses)
    return out


def curve(runs: Path, out_png: Path) -> str:
    """The three variants' score-vs-updates curves (``<task>/seed*/curve.json``), pooled over seeds."""
    lines = ["| task | updates | " + " | ".join(VARIANTS.values()) + " |", "|---|---|---|---|---|"]
    pooled = {}
    for task_dir in sorted(p for p in runs.iterdir() if p.is_dir()):
        files = sorted(task_dir.glob("seed*/curve.json"))
        if not files:
            continue
        per_seed = [_load(f) for f in files]
        for variant in VARIANTS:
            points = {}
            for c in per_seed:
                for p in c.get(variant, []):
                    points.setdefault(p["update"], []).append(p["score"])
            pooled[(task_dir.name, variant)] = sorted(points.items())
        updates = sorted(
            {u for (t, _), pts in pooled.items() if t == task_dir.name for u, _ in pts}
        )
        for u in updates:
            cells = []
            for variant in VARIANTS:
                scores = dict(pooled[(task_dir.name, variant)]).get(u, [])
                cells.append(_pool(scores, [float("nan")] * len(scores)))
            lines.append(f"| {task_dir.name} | {u} | " + " | ".join(cells) + " |")
    if pooled:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        tasks = sorted({t for t, _ in pooled})
        fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.5), squeeze=False)
        for ax, task in zip(axes[0], tasks):
            for variant, label in VARIANTS.items():
                pts = pooled.get((task, variant), [])
                if not pts:
                    continue
                xs = [u for u, _ in pts]
                means = [sum(v) / len(v) for _, v in pts]
                ses = [mean_se(v)[1] if len(v) > 1 else 0.0 for _, v in pts]
                ax.errorbar(xs, means, yerr=ses, marker="o", capsize=3, label=label)
            ax.set_xlabel("diffusion updates")
            ax.set_ylabel("normalized score (mean ± s.e. over seeds)")
            ax.set_title(task)
            ax.legend()
        fig.tight_layout()
        tmp = out_png.with_suffix(".tmp.png")
        fig.savefig(tmp, dpi=100)
        os.replace(tmp, out_png)
    return "\n".join(lines)


def _score_name(runs: Path, task: str) -> str:
    for f in sorted((runs / task).glob("seed*/results.json")):
        return _load(f)["score_name"]
    return "?"


def table1(runs: Path) -> str:
    lines = [
        "Ours: our PointMaze reference scores (random 0, expert controller 100). Paper: D4RL Maze2D.",
        "",
        "| task | method | ours | ours, D4RL constants | paper |",
        "|---|---|---|---|---|",
    ]
    for task, paper in PAPER_T1.items():
        if not (runs / task).is_dir():
            continue
        ours = {**baseline_scores(runs, task), **dadp_scores(runs, task)}
        d4rl = {
            **baseline_scores(runs, task, "d4rl_score"),
            **dadp_scores(runs, task, key="d4rl_score"),
        }
        for label in dict.fromkeys([*paper, *ours]):
            lines.append(
                f"| {task} | {label} | {ours.get(label, '—')} | {d4rl.get(label, '—')} | "
                f"{paper.get(label, '—')} |"
            )
    return "\n".join(lines)


def table2(runs: Path) -> str:
    lines = ["| task | method | ours (D4RL-normalized) | paper |", "|---|---|---|---|"]
    for task, paper in PAPER_T2.items():
        if not (runs / task).is_dir():
            continue
        ours = {**baseline_scores(runs, task), **dadp_scores(runs, task)}
        for label in dict.fromkeys([*paper, *ours]):
            lines.append(f"| {task} | {label} | {ours.get(label, '—')} | {paper.get(label, '—')} |")
    return "\n".join(lines)


def table3(runs: Path) -> str:
    lines = [
        "| task | DADP w/o alignment (ours / paper) | DADP-F (ours / paper) | DADP-I (ours / paper) |",
        "|---|---|---|---|",
    ]
    tasks = {**PAPER_T1, **PAPER_T2}
    for task, paper in tasks.items():
        ours = dadp_scores(runs, task)
        if all(v == "—" for v in ours.values()):
            continue
        cells = [f"{ours[label]} / {paper.get(label, '—')}" for label in VARIANTS.values()]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def seeds(runs: Path) -> str:
    """The ablation seed by seed: each variant's score, episode length, paired difference to the
    unaligned planner (same episodes and noise) and the simulator check of its plans; then per task
    the paired difference pooled over seeds (mean of the seeds' mean differences ± s.e. over seeds),
    over all the paired episodes (± s.e. over episodes; how many were better / worse), and the
    verdict of docs/locomotion.md's claim rule (both beyond 2 s.e.)."""
    head = (
        "| task | seed | variant | score | episode length | Δ vs diffuser (paired) "
        "| sim E norm. | E_F (VAE) | E_I (VAE) |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    pooled = [
        "",
        "| task | variant | Δ vs diffuser, pooled over seeds | over the paired episodes "
        "| episodes better / worse | claim rule | seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    for task_dir in sorted(p for p in runs.iterdir() if p.is_dir()):
        deltas: dict[str, list[float]] = {}
        episodes: dict[str, list[float]] = {}
        for f in sorted(task_dir.glob("seed*/results.json")):
            record = _load(f)["variants"]
            base = record.get("diffuser", {}).get("scores")
            for variant, v in record.items():
                pair = v.get("paired_vs_diffuser")
                check = v.get("plan_check", {})
                cells = [
                    task_dir.name,
                    f.parent.name[len("seed") :],
                    variant,
                    f"{v['score_mean']:.1f} ± {v['score_se']:.1f} ({v['episodes']})",
                    f"{v['episode_length_mean']:.0f}",
                    "–" if pair is None else f"{pair['mean']:+.1f} ± {pair['se']:.1f}",
                ] + [
                    format(check[k], ".4g") if k in check else "–"
                    for k in ("sim_e_normalized", "vae_e_forward", "vae_e_inverse")
                ]
                lines.append("| " + " | ".join(cells) + " |")
                if pair is not None:
                    deltas.setdefault(variant, []).append(pair["mean"])
                    if base is not None and v.get("scores") is not None:
                        diff = [a - b for a, b in zip(v["scores"], base, strict=True)]
                        episodes.setdefault(variant, []).extend(diff)
        for variant, d in deltas.items():
            e = episodes.get(variant, [])
            if e:
                m, se = mean_se(e)
                over = f"{m:+.1f} ± {se:.1f} ({len(e)})"
                counts = f"{sum(x > 0 for x in e)} / {sum(x < 0 for x in e)}"
            else:
                over = counts = "–"
            pooled.append(
                f"| {task_dir.name} | {variant} | {_pool(d, [float('nan')] * len(d))} | {over} "
                f"| {counts} | {claim_verdict(d, e)} | {len(d)} |"
            )
    return "\n".join(lines + pooled)


def sweep(runs: Path, out_png: Path) -> str:
    """Every tagged result (``results_<param>_<value>.json``) of every task: Fig. 5 (λ, β), Fig. 6 (k)."""
    lines = ["| task | tag | variant | score | seconds per env step |", "|---|---|---|---|---|"]
    points = {}
    for f in sorted(runs.glob("*/seed*/results_*.json")):
        task, tag = f.parts[-3], f.stem[len("results_") :]
        for variant, v in _load(f)["variants"].items():
            lines.append(
                f"| {task} | {tag} | {variant} | {v['score_mean']:.1f} ± {v['score_se']:.1f} | "
                f"{v['seconds_per_step']:.4f} |"
            )
            points.setdefault((task, tag.rsplit("_", 1)[0]), []).append(
                (tag, v["score_mean"], v["seconds_per_step"])
            )
    if points:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(points), figsize=(4 * len(points), 3), squeeze=False)
        for ax, ((task, param), pts) in zip(axes[0], sorted(points.items())):
            pts.sort(key=lambda p: float(p[0].rsplit("_", 1)[-1]))
            xs = [float(p[0].rsplit("_", 1)[-1]) for p in pts]
            ax.plot(xs, [p[1] for p in pts], "o-")
            ax.set_xscale("log" if min(xs) > 0 else "linear")
            ax.set_xlabel(param)
            ax.set_ylabel("normalized score")
            ax.set_title(task)
        fig.tight_layout()
        tmp = out_png.with_suffix(".tmp.png")
        fig.savefig(tmp, dpi=100)
        os.replace(tmp, out_png)
    return "\n".join(lines)


def _log_times(log: Path) -> tuple[float, float | None, float, bool]:
    """A job log's first line, the line where it got its job slot (``None``: none), its last
    line, as epoch seconds (Hydra's ``[%Y-%m-%d %H:%M:%S,%f]`` prefix), and whether it waited
    for a slot."""
    from datetime import datetime

    times, slot, waited = [], None, False
    for line in log.read_text(errors="replace").splitlines():
        if not line.startswith("[20"):
            continue
        try:
            t = datetime.strptime(line[1:24], "%Y-%m-%d %H:%M:%S,%f").timestamp()
        except ValueError:
            continue
        times.append(t)
        waited = waited or "] - waiting for one of " in line
        if slot is None and "] - job slot " in line:
            slot = t
    if not times:
        raise ValueError(f"{log}: no time-stamped lines")
    return times[0], slot, times[-1], waited


def timeline(runs: Path, out_png: Path) -> str:
    """When each job of ``runs`` (every folder Hydra recorded) was started, got its job slot
    (sweeps on the machine's job slots; "—": it was still waiting) and ended (its last results
    file; "—": no results, still running or stopped, drawn to its last log line): minutes from
    the first job's start, and a Gantt chart. Below: the wall clock from the first start to the
    last line or result, and the jobs' running minutes summed (over the wall clock: how many ran
    at once on average)."""
    import yaml

    rows = []  # (job, started, running from or None, ended or None, last seen)
    for record in sorted(runs.rglob(".hydra/hydra.yaml")):
        folder = record.parent.parent
        name = yaml.safe_load(record.read_text())["hydra"]["job"]["name"]
        log = folder / f"{name}.log"
        if not log.exists():
            continue
        first, slot, last, waited = _log_times(log)
        start = slot if slot is not None else (None if waited else first)
        results = [f.stat().st_mtime for f in folder.glob("results*.json")]
        end = max([last, *results]) if results else None
        rows.append((folder.relative_to(runs).as_posix(), first, start, end, max([last, *results])))
    if not rows:
        return "No job logs under " + str(runs)
    t0 = min(r[1] for r in rows)

    def minutes(t):
        return "—" if t is None else f"{(t - t0) / 60:.1f}"

    rows.sort(key=lambda r: (r[2] is None, r[2] or 0.0, r[0]))
    lines = [
        "| job | started (min) | running from (min) | ended (min) | ran (min) |",
        "|---|---|---|---|---|",
    ]
    for job, first, start, end, _ in rows:
        ran = "—" if start is None or end is None else f"{(end - start) / 60:.1f}"
        lines.append(f"| {job} | {minutes(first)} | {minutes(start)} | {minutes(end)} | {ran} |")
    wall = max(r[4] for r in rows) - t0
    busy = sum(r[4] - r[2] for r in rows if r[2] is not None)
    done = sum(r[3] is not None for r in rows)
    lines += [
        "",
        f"{len(rows)} jobs ({done} with results), wall clock {wall / 60:.1f} min, running "
        f"{busy / 60:.1f} job-minutes ({busy / wall:.2f} jobs at once on average)",
    ]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 0.35 * len(rows) + 1))
    for i, (_job, first, start, end, seen) in enumerate(rows):
        ax.barh(i, ((start or seen) - first) / 60, left=(first - t0) / 60, color="0.85")
        if start is not None:
            color = "C0" if end is not None else "C1"
            ax.barh(i, (seen - start) / 60, left=(start - t0) / 60, color=color)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("minutes (grey: waiting for a job slot; orange: no results)")
    fig.tight_layout()
    tmp = out_png.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, out_png)
    return "\n".join(lines)


KINDS = ("table1", "table2", "table3", "sweep", "curve", "seeds", "timeline")


def machines(runs: Path) -> list[str]:
    """One line per distinct machine and stack the jobs of ``runs`` ran on (``results*.json``'s
    ``machine``, written by the apps; older runs without it are not counted): a table's numbers
    compare with another's to the digit only where these match."""
    seen: dict[str, int] = {}
    for path in sorted(runs.rglob("results*.json")):
        record = _load(path).get("machine")
        if not isinstance(record, dict):
            continue
        packages = record.get("packages", {})
        flags = ", ".join(record.get("cpu_flags") or []) or "flags unknown"
        line = (
            f"{record.get('cpu')} ({flags}; ATen {record.get('cpu_capability')}), "
            f"torch {packages.get('torch')}, mujoco {packages.get('mujoco')}"
        )
        seen[line] = seen.get(line, 0) + 1
    return [f"{line}: {n} result file{'s' * (n != 1)}" for line, n in seen.items()]


def main(argv: list[str]) -> int:
    if len(argv) != 3 or argv[0] not in KINDS:
        print(__doc__, file=sys.stderr)
        return 2
    kind, runs, out = argv[0], Path(argv[1]), Path(argv[2])
    if not runs.is_dir():
        print(f"error: runs folder {runs} does not exist", file=sys.stderr)
        return 2
    if kind in ("sweep", "curve", "timeline"):
        plot = {"sweep": sweep, "curve": curve, "timeline": timeline}[kind]
        text = plot(runs, out.with_suffix(".png"))
    else:
        text = {"table1": table1, "table2": table2, "table3": table3, "seeds": seeds}[kind](runs)
    unfinished = unfinished_jobs(runs)
    if unfinished:
        text += "\n\nJobs without results (failed, or still running):\n\n" + "\n".join(
            f"- {line}" for line in unfinished
        )
        for line in unfinished:
            print(f"collect: {line}", file=sys.stderr)
    ran_on = machines(runs) if kind not in ("sweep", "curve", "timeline") else []
    if ran_on:
        text += "\n\nRan on: " + "; ".join(ran_on) + "."
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(text + "\n")
    os.replace(tmp, out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
