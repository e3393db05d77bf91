"""Eager vs compiled (vs CUDA-graphed on a GPU): plan latency at batch 1 and 64, and the training step.

    python benchmarks/bench_compile.py                       # CPU: eager, compile, frozen
    python benchmarks/bench_compile.py --device cuda         # GPU: eager, compile, compile + CUDA graphs

Hopper dims, H = 32, N = 20, full-size TemporalUnet, J, both VAEs (as bench_planner.py), DADP-I
planner. "compile" wraps the denoiser in ``torch.compile`` and builds the guide with
``compile=True`` (``torch.compile(torch.func.grad(objective))``: J's and the VAE's forward and
backward in one compiled graph); "frozen" also sets inductor's ``freezing`` (weights folded into
the denoiser's graph as constants: for planning with fixed weights only); "graphs" is
``mode="reduce-overhead"`` (CUDA graphs) on a GPU. Compilation time is printed separately (on CPU it
is minutes, which is why compiling is opt-in there). The training step is DiffusionLoss forward +
backward + Adam at batch 32 (compiled denoiser, not frozen). Medians of ``--repeats``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
import torch._inductor.config as inductor_config
from bench_planner import parts  # same folder: python benchmarks/bench_compile.py
from tensordict import TensorDict

from torchrl_dadp.modules import (
    DADPPlanner,
    make_guide,
)
from torchrl_dadp.objectives import DiffusionLoss


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def timed(fn, device, repeats):
    t0 = time.perf_counter()
    fn()
    sync(device)
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--modes", nargs="+", default=None, help="eager compile frozen graphs")
    args = parser.parse_args()
    device = torch.device(args.device)
    torch.set_num_threads(args.threads)
    modes = args.modes or (
        ["eager", "compile", "graphs"] if device.type == "cuda" else ["eager", "compile", "frozen"]
    )
    name = (
        torch.cuda.get_device_name(device)
        if device.type == "cuda"
        else f"CPU, {args.threads} threads"
    )
    print(f"device: {name}")
    print(
        "| mode | plan batch 1 (s) | plan batch 64 (s) | train step batch 32 (ms) | first call (s) |"
    )
    print("|---|---|---|---|---|")
    for mode in modes:
        model, J, fwd, inv = parts("hopper", device)
        net = model.denoiser
        inductor_config.freezing = mode == "frozen"
        compile_mode = "reduce-overhead" if mode == "graphs" else "default"
        if mode != "eager":
            if mode == "frozen":
                for p in net.parameters():
                    p.requires_grad_(False)
            model.denoiser = torch.compile(net, mode=compile_mode, dynamic=False)
        guide, _ = make_guide(
            "dadp-i",
            return_predictor=J,
            forward_energy=fwd,
            inverse_energy=inv,
            lam=0.9,
            beta=0.1,
            compile={"mode": compile_mode} if mode != "eager" else False,
        )
        row, first_total = [], 0.0
        for batch in (1, 64):
            planner = DADPPlanner(
                model.eval(), horizon=32, guide=guide, return_predictor=J, num_candidates=batch
            ).to(device)
            obs = torch.randn(1, 11, device=device)
            first, median = timed(
                lambda p=planner, o=obs: p.proposal(o, None), device, args.repeats
            )
            row.append(median)
            first_total += first
        if mode == "frozen":  # frozen weights cannot be trained: time the step with a fresh model
            model, *_ = parts("hopper", device)
            model.denoiser = torch.compile(model.denoiser, dynamic=False)
        loss = DiffusionLoss(model.train())
        opt = torch.optim.Adam([p for p in loss.parameters() if p.requires_grad], lr=2e-4)
        batch = TensorDict(
            {"observation": torch.randn(32, 32, 11), "action": torch.randn(32, 32, 3)}, [32, 32]
        ).to(device)

        def step(loss=loss, opt=opt, batch=batch):
            out = loss(batch)["loss_diffusion"]
            opt.zero_grad()
            out.backward()
            opt.step()

        first, median = timed(step, device, args.repeats)
        first_total += first
        print(f"| {mode} | {row[0]:.3f} | {row[1]:.3f} | {1e3 * median:.1f} | {first_total:.1f} |")


if __name__ == "__main__":
    main()
