"""Where the time of one DADP plan goes, and how fast the U-Net runs against this machine's matmul.

    python benchmarks/profile_planner.py [--batch 64] [--threads 2] [--repeats 5]

Hopper dims (observation 11, action 3), H = 32, N = 20 DDPM steps, full-size TemporalUnet
(3.96M parameters), J and both VAEs at the paper's sizes. One plan = N denoiser calls + N guide
gradients (J and/or E) + the sampler's arithmetic. Each part is timed alone on the same inputs
(medians of ``--repeats``), the remainder of a whole DADP-F plan is "sampler + Python".
FLOPs of one U-Net forward are counted with ``torch.utils.flop_counter`` and divided by its
time; the reference is a 1024^3 float32 matmul on the same threads. The FLOPs of a whole DADP-F
plan (N U-Net forwards, N forward + input-gradient passes through J and E_F) divided by that
matmul rate give the plan's float32 floor on this machine.
"""

from __future__ import annotations

import argparse

import torch
from bench_models import timed  # same folder: python benchmarks/profile_planner.py
from bench_planner import parts as paper_parts
from torch.utils.flop_counter import FlopCounterMode

from torchrl_dadp.modules import (
    DADPPlanner,
    make_guide,
)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    n_steps, horizon, b = 20, 32, args.batch
    model, J, fwd, inv = paper_parts("hopper")
    net = model.denoiser
    x = torch.randn(b, horizon, 14)
    t = torch.full((b,), 10, dtype=torch.long)

    def unet():
        with torch.no_grad():
            net(x, t)

    def grad_of(f):
        def run():
            mu = x.detach().requires_grad_(True)
            (g,) = torch.autograd.grad(f(mu).sum(), mu)
            return g

        return run

    parts = {
        "U-Net forward (x N)": timed(unet, args.repeats) * n_steps,
        "J gradient (x N)": timed(grad_of(lambda m: J(m, t)), args.repeats) * n_steps,
        "E_F gradient (x N)": timed(grad_of(fwd), args.repeats) * n_steps,
        "E_I gradient (x N)": timed(grad_of(inv), args.repeats) * n_steps,
    }
    plans = {}
    obs = torch.randn(1, 11)
    for variant in ("diffuser", "dadp-f", "dadp-i"):
        guide, pre = make_guide(
            variant, return_predictor=J, forward_energy=fwd, inverse_energy=inv, lam=0.9, beta=0.1
        )
        planner = DADPPlanner(
            model, horizon=horizon, guide=guide, pre_guide=pre, return_predictor=J, num_candidates=b
        )
        plans[variant] = timed(lambda p=planner: p.proposal(obs, None), args.repeats)

    def flops(fn) -> int:
        with FlopCounterMode(display=False) as counter:
            fn()
        return counter.get_total_flops()

    unet_flops = flops(unet)
    # FLOPs of one DADP-F plan: N x (U-Net forward + J and E_F forward and input-gradient backward)
    # (FlopCounterMode cannot watch autograd.grad: count a .backward() with the weights frozen)
    weights = [p for p in (*J.parameters(), *fwd.parameters()) if p.requires_grad]
    for p in weights:
        p.requires_grad_(False)
    leaf = x.detach().requires_grad_(True)
    guide_flops = flops(lambda: (J(leaf, t) - fwd(leaf)).sum().backward())
    for p in weights:
        p.requires_grad_(True)
    plan_flops = n_steps * (unet_flops + guide_flops)
    unet_time = parts["U-Net forward (x N)"] / n_steps
    a, c = torch.randn(1024, 1024), torch.randn(1024, 1024)
    mm_time = timed(lambda: a @ c, args.repeats + 5)
    mm_gflops = 2 * 1024**3 / mm_time / 1e9

    total = plans["dadp-f"]
    print(f"one DADP-F plan, batch {b}, {args.threads} threads: {total:.3f} s")
    print("| part | seconds per plan | share of a DADP-F plan |")
    print("|---|---|---|")
    accounted = (
        parts["U-Net forward (x N)"] + parts["J gradient (x N)"] + parts["E_F gradient (x N)"]
    )
    for name, seconds in parts.items():
        share = "" if name == "E_I gradient (x N)" else f"{100 * seconds / total:.0f} %"
        print(f"| {name} | {seconds:.3f} | {share} |")
    print(
        f"| sampler + Python (remainder) | {total - accounted:.3f} | {100 * (total - accounted) / total:.0f} % |"
    )
    print()
    for variant, seconds in plans.items():
        print(f"plan {variant}: {seconds:.3f} s ({seconds / plans['diffuser']:.3f} x diffuser)")
    print(
        f"U-Net forward: {unet_flops / 1e9:.2f} GFLOP in {1e3 * unet_time:.1f} ms = "
        f"{unet_flops / unet_time / 1e9:.1f} GFLOP/s; 1024^3 matmul: {mm_gflops:.1f} GFLOP/s "
        f"({100 * unet_flops / unet_time / 1e9 / mm_gflops:.0f} % of it)"
    )
    floor = plan_flops / (mm_gflops * 1e9)
    print(
        f"one DADP-F plan: {plan_flops / 1e9:.1f} GFLOP = {floor:.3f} s at the matmul's rate "
        f"(the float32 floor on this machine); measured {total:.3f} s = {100 * floor / total:.0f} % of that rate"
    )


if __name__ == "__main__":
    main()
