"""Plan latency with glibc's default allocator settings and with ``torchrl_dadp.runtime.keep_freed_memory()``.

    python benchmarks/bench_allocator.py [--rounds 2] [--repeats 5] [--threads 2]

The setting is per process, so each measurement is a fresh subprocess (this script with
``--worker default|keep``), alternating between the two settings for ``--rounds`` rounds so machine
noise hits both alike. A worker builds the paper-sized Hopper parts (``bench_planner.parts``),
warms up, and times DADP-F plans at batch 1 and 64 (H = 32, N = 20) and J's gradient at batch 64;
the parent prints the medians over all rounds and the ratios default / keep.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path


def worker(setting: str, repeats: int, threads: int) -> dict[str, float]:
    import torch
    from bench_models import timed
    from bench_planner import parts

    from torchrl_dadp.modules import DADPPlanner, make_guide
    from torchrl_dadp.runtime import keep_freed_memory

    if setting == "keep" and not keep_freed_memory():
        raise SystemExit("keep_freed_memory() was refused (not glibc?)")
    torch.set_num_threads(threads)
    model, J, fwd, _ = parts("hopper")
    guide, _ = make_guide("dadp-f", return_predictor=J, forward_energy=fwd, lam=0.9, beta=0.1)
    obs = torch.randn(1, 11)
    x, t = torch.randn(64, 32, 14), torch.full((64,), 10)

    def j_grad():
        mu = x.clone().requires_grad_(True)
        torch.autograd.grad(J(mu, t).sum(), mu)

    cases = {"J gradient, batch 64": j_grad}
    for b in (1, 64):
        planner = DADPPlanner(model, horizon=32, guide=guide, return_predictor=J, num_candidates=b)
        cases[f"DADP-F plan, batch {b}"] = lambda p=planner: p.proposal(obs, None)
    return {name: timed(fn, repeats, warmup=1) for name, fn in cases.items()}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--worker", choices=["default", "keep"], default=None, help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.repeats, args.threads)))
        return
    results: dict[str, dict[str, list[float]]] = {"default": {}, "keep": {}}
    for _ in range(args.rounds):
        for setting in ("default", "keep"):
            cmd = [sys.executable, str(Path(__file__)), "--worker", setting]
            cmd += ["--repeats", str(args.repeats), "--threads", str(args.threads)]
            line = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            for name, value in json.loads(line.strip().splitlines()[-1]).items():
                results[setting].setdefault(name, []).append(value)
    print(f"{args.threads} CPU threads, {args.rounds} rounds of {args.repeats} repeats per setting")
    print("| what | glibc default | keep_freed_memory() | default / keep |")
    print("|---|---|---|---|")
    for name in results["default"]:
        a, b = (statistics.median(results[s][name]) for s in ("default", "keep"))
        print(f"| {name} | {a * 1e3:.1f} ms | {b * 1e3:.1f} ms | {a / b:.2f} |")


if __name__ == "__main__":
    main()
