"""Planner benchmark: seconds per plan for diffuser, dadp-f and dadp-i, and the alignment overhead.

    python benchmarks/bench_planner.py [--repeats 7] [--threads 2] [--env hopper|walker2d|halfcheetah]

Hopper dims by default (observation 11, action 3, transition 14; ``--env`` for the others), horizon H = 32, N = 20 DDPM steps, full-size
TemporalUnet (3.96M parameters), ReturnPredictor J and dynamics VAEs (hidden 256, latent 32).
``diffuser`` is the paper's "w/o alignment" (λJ guidance on μ, β = 0); ``dadp-f`` / ``dadp-i`` add
βE^F / βE^I. One plan = one guided reverse chain over a batch of candidates (1 or 64) plus ranking by J.
Each variant runs twice, with this project's fast paths (fast Mish, cached step projections)
and without them (``reference``: ATen's Mish, every projection recomputed), interleaved within
each repeat so machine noise hits them alike (with the fast paths also DADP-F / DADP-I whose VAE
MLPs run in bfloat16, ``DynamicsEnergy(dtype=torch.bfloat16)``, "bf16 E"); medians are printed
with the before/after ratio,
the targets (batch 1 <= 0.1 s, batch 64 <= 0.75 s) and the ratios dadp / diffuser (paper
Table 5: 1.04-1.05x; target <= 1.03).
"""

from __future__ import annotations

import argparse
import copy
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
DIMS = {"hopper": (11, 3), "walker2d": (17, 6), "halfcheetah": (17, 6)}
# Paper Table 5 (seconds per plan, RTX 2080 Ti, medium-replay): diffuser, dadp-f, dadp-i
PAPER_TABLE5 = {
    "halfcheetah": (1.16, 1.22, 1.22),
    "hopper": (1.81, 1.92, 1.88),
    "walker2d": (1.77, 1.80, 1.87),
}


def parts(env: str = "hopper", device="cpu"):
    """``(model, J, forward energy, inverse energy)`` at the paper's sizes, seeded (H = 32, N = 20)."""
    torch.manual_seed(0)
    obs_dim, act_dim = DIMS[env]
    layout = TransitionLayout(obs_dim, act_dim)
    net = TemporalUnet(layout.transition_dim)
    model = TrajectoryDiffusion(net, layout, num_steps=20).to(device).eval()
    J = ReturnPredictor(layout.transition_dim, 32).to(device).eval()
    fwd = DynamicsEnergy(ForwardDynamicsVAE(obs_dim, act_dim).to(device), layout)
    inv = DynamicsEnergy(InverseDynamicsVAE(obs_dim, act_dim).to(device), layout)
    return model, J, fwd, inv


def reference(module: torch.nn.Module) -> torch.nn.Module:
    """A copy of ``module`` without this project's fast paths: ATen's Mish, no cached step projections.

    The "before" of every before/after ratio the benchmarks print (same weights, same math)."""
    from torchrl_dadp.modules.models.temporal_unet import Mish

    module = copy.deepcopy(module)
    for parent in list(module.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, Mish):
                setattr(parent, name, torch.nn.Mish())
        projections = getattr(parent, "_projections", None)
        if projections is not None:
            projections.get = lambda owner, t: {}
    return module


def build(batch: int, env: str = "hopper", fast: bool = True):
    model, J, fwd, inv = parts(env)
    if not fast:
        model.denoiser, J = reference(model.denoiser), reference(J)
    planners = {}
    for variant in VARIANTS:
        guide, pre = make_guide(
            variant, return_predictor=J, forward_energy=fwd, inverse_energy=inv, lam=0.9, beta=0.1
        )
        planners[variant] = DADPPlanner(
            model, horizon=32, guide=guide, pre_guide=pre, return_predictor=J, num_candidates=batch
        )
    if fast:  # the alignment's VAE MLPs in bfloat16 (DynamicsEnergy(dtype=...))
        for variant in ("dadp-f", "dadp-i"):
            energy = fwd if variant == "dadp-f" else inv
            low = DynamicsEnergy(energy.vae, energy.layout, dtype=torch.bfloat16)
            guide, _ = make_guide(
                variant,
                return_predictor=J,
                forward_energy=low,
                inverse_energy=low,
                lam=0.9,
                beta=0.1,
            )
            planners[variant + " bf16 E"] = DADPPlanner(
                model, horizon=32, guide=guide, return_predictor=J, num_candidates=batch
            )
    return planners


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--env", choices=sorted(DIMS), default="hopper", help="dimensions of")
    parser.add_argument("--markdown", default=None, help="also write a Table 5 row file here")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    obs = torch.randn(1, DIMS[args.env][0])
    results = {}
    for batch in (1, 64):
        planners = {
            (variant, kind): planner
            for kind in ("before", "fast")
            for variant, planner in build(batch, args.env, fast=kind == "fast").items()
        }
        times = {key: [] for key in planners}
        for repeat in range(args.repeats + 1):
            for key, planner in planners.items():
                t0 = time.perf_counter()
                planner.proposal(obs, None)
                if repeat:  # the first round warms up
                    times[key].append(time.perf_counter() - t0)
        for variant in ("dadp-f bf16 E", "dadp-i bf16 E"):
            results[variant, batch] = statistics.median(times[variant, "fast"])
            print(f"{variant} batch={batch} {results[variant, batch]:.3f} s")
        for variant in VARIANTS:
            before = statistics.median(times[variant, "before"])
            results[variant, batch] = statistics.median(times[variant, "fast"])
            print(
                f"{variant} batch={batch} {results[variant, batch]:.3f} s "
                f"(before the fast paths {before:.3f} s: x{before / results[variant, batch]:.2f})"
            )
    targets = {1: 0.1, 64: 0.75}
    for batch in (1, 64):
        worst = max(results[v, batch] for v in ("dadp-f", "dadp-i"))
        print(
            f"target batch={batch}: dadp <= {targets[batch]} s: {worst:.3f} s "
            f"({'met' if worst <= targets[batch] else f'missed by x{worst / targets[batch]:.2f}'})"
        )
        for variant in ("dadp-f", "dadp-i", "dadp-f bf16 E", "dadp-i bf16 E"):
            ratio = results[variant, batch] / results["diffuser", batch]
            print(f"ratio {variant}/diffuser batch={batch} {ratio:.3f} (target <= 1.03)")
    if args.markdown:
        paper = PAPER_TABLE5[args.env]
        cells = [f"{results[v, 64]:.3f} (paper {p:.2f})" for v, p in zip(VARIANTS, paper)]
        ratios = [results[v, 64] / results["diffuser", 64] for v in VARIANTS[1:]]
        row = (
            f"| {args.env} | " + " | ".join(cells) + " | " + " / ".join(f"{r:.2f}" for r in ratios)
        )
        with open(args.markdown, "a") as f:
            f.write(row + " |\n")


if __name__ == "__main__":
    main()
