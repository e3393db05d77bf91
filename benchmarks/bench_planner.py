"""Planner benchmark: seconds per plan for diffuser, dadp-f and dadp-i, and the alignment overhead.

    python benchmarks/bench_planner.py [--repeats 7] [--threads 2]

Hopper dims (observation 11, action 3, transition 14), horizon H = 32, N = 20 DDPM steps, full-size
TemporalUnet (3.96M parameters), ReturnPredictor J and dynamics VAEs (hidden 256, latent 32).
``diffuser`` is the paper's "w/o alignment" (λJ guidance on μ, β = 0); ``dadp-f`` / ``dadp-i`` add
βE^F / βE^I. One plan = one guided reverse chain over a batch of candidates (1 or 64) plus ranking by J.
Variants are interleaved within each repeat so machine noise hits them alike; medians are printed,
then the ratios dadp / diffuser (paper Table 5: 1.04-1.05x).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
)

VARIANTS = ("diffuser", "dadp-f", "dadp-i")


def build(batch: int):
    torch.manual_seed(0)
    layout = TransitionLayout(11, 3)
    model = TrajectoryDiffusion(TemporalUnet(14), layout, num_steps=20).eval()
    J = ReturnPredictor(14, 32).eval()
    fwd = DynamicsEnergy(ForwardDynamicsVAE(11, 3), layout)
    inv = DynamicsEnergy(InverseDynamicsVAE(11, 3), layout)
    planners = {}
    for variant in VARIANTS:
        guide, pre = make_guide(
            variant, return_predictor=J, forward_energy=fwd, inverse_energy=inv, lam=0.9, beta=0.1
        )
        planners[variant] = DADPPlanner(
            model, horizon=32, guide=guide, pre_guide=pre, return_predictor=J, num_candidates=batch
        )
    return planners


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    obs = torch.randn(1, 11)
    results = {}
    for batch in (1, 64):
        planners = build(batch)
        times = {v: [] for v in VARIANTS}
        for repeat in range(args.repeats + 1):
            for variant, planner in planners.items():
                planner.reset()
                t0 = time.perf_counter()
                planner._plan(obs, None)
                if repeat:  # the first round warms up
                    times[variant].append(time.perf_counter() - t0)
        for variant in VARIANTS:
            results[variant, batch] = statistics.median(times[variant])
            print(f"{variant} batch={batch} {results[variant, batch]:.3f} s")
    for batch in (1, 64):
        for variant in ("dadp-f", "dadp-i"):
            ratio = results[variant, batch] / results["diffuser", batch]
            print(f"ratio {variant}/diffuser batch={batch} {ratio:.3f}")


if __name__ == "__main__":
    main()
