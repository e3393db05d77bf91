"""How large one guided step αΣ^i g (Eq. 19) is in a trained planner's evaluation episodes.

    python benchmarks/guided_step_size.py --source <run folder or pretrained:NAME> \
        [--variants dadp-f dadp-i] [--episodes 10] [--seed 100] [--threads 1] [--json out.json] \
        [--set beta_inverse=0.1 ...]

``DADPGuide(max_shift=...)`` bounds each entry of αΣ^i g (normalized units). A default bound must
leave every ordinary step alone, so it has to lie above the largest entry a trained planner takes.
This script evaluates the planner of ``--source`` on ``--episodes`` episodes of its task (batched,
as the apps evaluate; ``--seed`` 100 by default: validation episodes, not the reported ones) and
records every guided step of every plan: the largest |entry| of αΣ^i g per plan and diffusion
step i, before any bound (the step the paper's form takes). It prints, per variant, the largest
entry, its diffusion step, the 99th percentile and the median of the per-plan maxima, how many
plan-steps exceed 1, 10, 100 and 1000 units, and the score. A bound above the largest entry leaves
every plan bit for bit the paper's; ``--set max_shift=10`` evaluates with one (``--set`` changes
any :class:`~torchrl_dadp.modules.PlannerSpec` field). For scale: a limits normalizer maps the
data to [-1, 1], a Gaussian one to unit spread.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict

import numpy as np
import torch
from omegaconf import OmegaConf

from torchrl_dadp import load_planner
from torchrl_dadp.envs import EvalTask, evaluate_planner
from torchrl_dadp.pretrained import is_bundle_source, read_pretrained

THRESHOLDS = (1.0, 10.0, 100.0, 1000.0)


class StepRecorder:
    """Records ``max |αΣ^i g|`` per plan at every guided step of ``guide`` (all targets)."""

    def __init__(self, guide):
        self.guide = guide
        self.maxima: dict[int, list[np.ndarray]] = defaultdict(list)  # step i -> per-plan maxima
        self._step = None
        step_size, gradient = guide.step_size, guide.gradient
        through = guide.gradient_through_denoiser

        def recorded_step_size(variance, t):
            self._step = step_size(variance, t)
            return self._step

        def record(grad, t):
            shift = (self._step * grad).abs().flatten(1).amax(1)
            self.maxima[int(t.reshape(-1).max())].append(shift.detach().double().numpy())
            return grad

        guide.step_size = recorded_step_size
        guide.gradient = lambda x, t, **kw: record(gradient(x, t, **kw), t)
        guide.gradient_through_denoiser = lambda x, t, *a: record(through(x, t, *a), t)

    def summary(self) -> dict:
        if not self.maxima:
            return {"guided_steps": 0}
        per_step = {i: np.concatenate(v) for i, v in sorted(self.maxima.items())}
        every = np.concatenate(list(per_step.values()))
        worst_step = max(per_step, key=lambda i: per_step[i].max())
        return {
            "guided_steps": int(every.size),
            "max": float(every.max()),
            "max_at_step": int(worst_step),
            "p99": float(np.percentile(every, 99)),
            "median": float(np.median(every)),
            "above": {f"{t:g}": int((every > t).sum()) for t in THRESHOLDS},
            "max_per_step": {str(i): float(v.max()) for i, v in per_step.items()},
        }


def _task(source) -> EvalTask:
    if is_bundle_source(source):
        return EvalTask(**read_pretrained(source).card["task"])
    from pathlib import Path

    folder = Path(source)
    folder = folder.parent if folder.name == "checkpoints" else folder
    results = json.loads((folder / "results.json").read_text())
    return EvalTask.from_config(OmegaConf.create(results["config"]))


def _override(item: str) -> tuple[str, object]:
    field, sep, value = item.partition("=")
    if not sep:
        raise SystemExit(f"--set {item!r}: expected FIELD=VALUE (e.g. beta_inverse=0.1)")
    try:
        return field, json.loads(value)
    except json.JSONDecodeError:
        return field, value


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--source", required=True)
    parser.add_argument("--variants", nargs="+", default=None)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", default=None, help="also write the summaries here")
    parser.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="PlannerSpec fields to change (load_planner's overrides), e.g. beta_inverse=0.1",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    task = _task(args.source)
    probe = task.make_env(None)
    action_spec = probe.action_spec
    probe.close()
    if args.variants is None:
        from torchrl_dadp.checkpoints import read_run_planner

        if is_bundle_source(args.source):
            args.variants = list(read_pretrained(args.source).planner_payload("")["variants"])
        else:
            args.variants = list(read_run_planner(args.source)[1]["variants"])
    overrides = dict(_override(item) for item in args.set)
    out = {}
    for variant in args.variants:
        planner = load_planner(args.source, variant, action_spec=action_spec, **overrides)
        guide = planner.guide
        recorder = StepRecorder(guide) if guide is not None and guide.active else None
        start = time.perf_counter()
        summary, _, _ = evaluate_planner(planner, task, episodes=args.episodes, seed=args.seed)
        row = recorder.summary() if recorder is not None else {"guided_steps": 0}
        row.update(
            score=summary["score_mean"],
            score_se=summary["score_se"],
            episodes=summary["episodes"],
            seconds=time.perf_counter() - start,
            max_shift=getattr(planner.guide, "max_shift", None),
        )
        out[variant] = row
        if row["guided_steps"]:
            above = ", ".join(f">{t}: {n}" for t, n in row["above"].items())
            print(
                f"{variant}: max |αΣg| {row['max']:.4g} (diffusion step {row['max_at_step']}), "
                f"p99 {row['p99']:.4g}, median {row['median']:.4g} over {row['guided_steps']} "
                f"plan-steps ({above}); score {row['score']:.1f} ± {row['score_se']:.1f} "
                f"over {row['episodes']} episodes, {row['seconds']:.0f} s",
                flush=True,
            )
        else:
            print(f"{variant}: no guided step; score {row['score']:.1f} ± {row['score_se']:.1f}")
    if args.json:
        with open(args.json, "w") as f:
            record = {"source": args.source, "seed": args.seed, "set": overrides, "variants": out}
            json.dump(record, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
