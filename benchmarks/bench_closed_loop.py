"""Fast planner settings against closed-loop DDPM at the same episodes: score and seconds per decision.

    python benchmarks/bench_closed_loop.py [--task maze2d-umaze] [--episodes 10] [--variant dadp-f] [--reuse]
    python benchmarks/bench_closed_loop.py --task hopper-medium --episodes 5 --ddim-steps 5 \
        --run-dir outputs/dadp/hopper-medium/cpu-v2 --set diffusion.steps=10000 env.max_episode_steps=200 \
        --closed-loop-fast 4

Runs the end-to-end app (``examples/dadp/dadp.py``, its default preset) once per planner setting
with ``eval.episodes`` / ``eval.variants`` / ``eval.tag`` overrides; the stages already trained in
the run folder are reused (the first call trains them: the main job, ~18 min on 2 cores). Settings:
closed-loop DDPM (``planner.replan_every=1``, the reference), the task's own replanning rate, and
few-step DDIM at that rate; ``--closed-loop-fast K`` adds two closed-loop settings with K denoiser calls
per decision (K-step DDIM, warm starts at step K - 1). Prints score mean ± s.e., ms per environment step (simulator included)
and the cost ratio to closed loop. ``--reuse`` reads ``results_<tag>.json`` files that exist instead
of re-running them. All runs use glibc's default allocator (``keep_freed_memory=false``).
``--run-dir`` evaluates the stages of another run folder; ``--set`` adds app overrides to every run
(the settings that folder was trained with).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="maze2d-umaze")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--variant", default="dadp-f")
    parser.add_argument("--ddim-steps", type=int, default=8)
    parser.add_argument("--reuse", action="store_true", help="read existing results_<tag>.json")
    parser.add_argument(
        "--run-dir", type=Path, help="run folder (default outputs/dadp/<task>/<preset>)"
    )
    parser.add_argument("--set", nargs="*", default=[], help="extra app overrides for every run")
    parser.add_argument(
        "--closed-loop-fast",
        type=int,
        metavar="K",
        help="also replan every step with K-step DDIM and with warm starts at step K - 1 (K calls)",
    )
    args = parser.parse_args()
    n = args.episodes
    settings = {
        f"ddpm_r1_{n}ep": ("closed-loop DDPM (replan every step)", ["planner.replan_every=1"]),
        f"ddpm_task_{n}ep": ("DDPM, the task's replanning", []),
        f"ddim_{args.ddim_steps}_{n}ep": (
            f"DDIM {args.ddim_steps} steps, the task's replanning",
            ["planner.sampler=ddim", f"planner.num_sample_steps={args.ddim_steps}"],
        ),
    }
    k = args.closed_loop_fast
    if k:
        settings[f"ddim_{k}_r1_{n}ep"] = (
            f"DDIM {k} steps, replan every step",
            ["planner.replan_every=1", "planner.sampler=ddim", f"planner.num_sample_steps={k}"],
        )
        settings[f"warm_{k - 1}_r1_{n}ep"] = (
            f"warm start at step {k - 1} ({k} denoiser calls), replan every step",
            ["planner.replan_every=1", f"planner.warm_start={k - 1}"],
        )
    run_dir = (args.run_dir or ROOT / "outputs" / "dadp" / args.task / args.preset).resolve()
    rows = []
    for tag, (label, overrides) in settings.items():
        result = run_dir / f"results_{tag}.json"
        if not (args.reuse and result.exists()):
            cmd = [sys.executable, str(ROOT / "examples" / "dadp" / "dadp.py")]
            cmd += [f"task={args.task}", f"preset={args.preset}", f"eval.episodes={n}"]
            cmd += [f"eval.variants=[{args.variant}]", f"eval.tag={tag}", "keep_freed_memory=false"]
            cmd += [f"hydra.run.dir={run_dir}", *args.set]
            subprocess.run(cmd + overrides, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        stats = json.loads(result.read_text())["variants"][args.variant]
        rows.append((label, stats["score_mean"], stats["score_se"], stats["seconds_per_step"]))
    reference = rows[0][3]
    print(f"{args.task}, {args.variant}, the same {n} episodes")
    print("| planner setting | score mean ± s.e. | ms per env step | cost vs closed loop |")
    print("|---|---|---|---|")
    for label, score, se, seconds in rows:
        print(
            f"| {label} | {score:.1f} ± {se:.1f} | {1e3 * seconds:.2f} | 1/{reference / seconds:.1f} |"
        )


if __name__ == "__main__":
    main()
