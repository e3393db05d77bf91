"""bfloat16 (AMX on recent Xeons) against float32 for planning: is lower precision a fast path here?

    python benchmarks/bench_precision.py [--repeats 7] [--threads 2]

Hopper dims, H = 32, N = 20, the paper-sized parts of ``bench_planner.parts``. "bf16" runs bfloat16
copies of the denoiser, J and the forward VAE (inputs cast in, outputs cast back to float32; the
sampler's arithmetic stays float32). Prints medians (interleaved repeats) and the ratios for the
E_F gradient alone, one U-Net forward, and a whole DADP-F plan at batch 1 and 64. Not an option of
the library: the plan-level gain is small and batch 1 is slower (see the README).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
from bench_planner import parts  # same folder: python benchmarks/bench_precision.py

from torchrl_dadp.modules import DADPPlanner, make_guide


class _Cast(torch.nn.Module):
    """A bfloat16 copy of ``module``: float32 in, float32 out."""

    def __init__(self, module: torch.nn.Module):
        super().__init__()
        self.module = copy.deepcopy(module).bfloat16()
        self.kind = getattr(module, "kind", None)

    def forward(self, x, *args):
        return self.module(x.bfloat16(), *args).float()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model, J, fwd, _ = parts("hopper")
    half_model = copy.copy(model)
    half_model.denoiser = _Cast(model.denoiser)
    nets = {"fp32": (model, J, fwd), "bf16": (half_model, _Cast(J), _Cast(fwd))}
    obs = torch.randn(1, 11)
    cases = {}
    for prec, (m, j, e) in nets.items():
        x64 = torch.randn(64, 32, 14)

        def energy_grad(e=e, x=x64):
            mu = x.clone().requires_grad_(True)
            torch.autograd.grad(e(mu).sum(), mu)

        cases["E_F gradient, batch 64", prec] = energy_grad
        for b in (1, 64):
            x, t = torch.randn(b, 32, 14), torch.full((b,), 10)

            def forward(m=m, x=x, t=t):
                with torch.no_grad():
                    m.denoiser(x, t)

            guide, _ = make_guide("dadp-f", return_predictor=j, forward_energy=e, lam=0.9, beta=0.1)
            planner = DADPPlanner(m, horizon=32, guide=guide, return_predictor=j, num_candidates=b)
            cases[f"U-Net forward, batch {b}", prec] = forward
            cases[f"DADP-F plan, batch {b}", prec] = lambda p=planner: p.proposal(obs, None)
    times = {key: [] for key in cases}
    for repeat in range(args.repeats + 1):
        for key, fn in cases.items():
            t0 = time.perf_counter()
            fn()
            if repeat:  # the first round warms up
                times[key].append(time.perf_counter() - t0)
    print(
        f"{args.threads} CPU threads; bf16 matmul support: {torch.backends.mkldnn.is_available()}"
    )
    print("| what | float32 | bfloat16 | float32 / bfloat16 |")
    print("|---|---|---|---|")
    for what in dict.fromkeys(k for k, _ in cases):
        a, b = (statistics.median(times[what, p]) for p in ("fp32", "bf16"))
        print(f"| {what} | {a * 1e3:.1f} ms | {b * 1e3:.1f} ms | {a / b:.2f} |")


if __name__ == "__main__":
    main()
