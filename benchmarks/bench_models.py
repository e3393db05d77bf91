"""Model benchmark: diffusion train step and denoiser forward at Hopper dimensions.

    python benchmarks/bench_models.py [--repeats 15] [--threads 2]

Hopper dims: observation 11 + action 3 (transition 14), horizon 32, TemporalUnet(dim=32,
dim_mults=(1, 2, 4, 8)) = 3,956,302 parameters, 20 diffusion steps. Prints medians over
``--repeats`` timed calls after 3 warm-ups:

* train step: DiffusionLoss forward + backward + Adam step + EMA SoftUpdate, batch 32;
* one denoising forward (no grad) at batch 1 and 64;

each with this project's fast paths (fast Mish, cached step projections, fused Adam via
``make_adam``) and without them ("before": ATen's Mish, PyTorch's default Adam), with the ratio;
and one Mish on a 64 x 256 x 4 activation (no grad). The cases are interleaved within each repeat.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch
from bench_planner import reference  # same folder: python benchmarks/bench_models.py
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from torchrl_dadp.modules import TemporalUnet, TrajectoryDiffusion, TransitionLayout
from torchrl_dadp.objectives import DiffusionLoss
from torchrl_dadp.trainers import make_adam


def timed(fn, repeats: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    layout = TransitionLayout(11, 3)
    batch = TensorDict(
        {"observation": torch.randn(32, 32, 11), "action": torch.randn(32, 32, 3)}, [32, 32]
    )
    net = TemporalUnet(14)
    print(f"params {sum(p.numel() for p in net.parameters()):,}")
    from torchrl_dadp.modules.models.temporal_unet import mish

    cases = {}
    for kind in ("before", "fast"):
        torch.manual_seed(0)
        denoiser = net if kind == "fast" else reference(net)
        model = TrajectoryDiffusion(denoiser, layout, num_steps=20)
        loss = DiffusionLoss(model, action_weight=10.0)
        ema = SoftUpdate(loss, eps=0.995)
        if kind == "fast":
            opt = make_adam(loss.parameters(), lr=2e-4)
        else:
            opt = torch.optim.Adam(loss.parameters(), lr=2e-4)

        def train_step(loss=loss, opt=opt, ema=ema, model=model):
            model.train()
            out = loss(batch)
            opt.zero_grad()
            out["loss_diffusion"].backward()
            opt.step()
            ema.step()
            model.eval()

        cases["train", kind] = train_step
        for b in (1, 64):
            x, t = torch.randn(b, 32, 14), torch.full((b,), 10)

            def forward(x=x, t=t, m=model):
                with torch.no_grad():
                    m(x, t)

            cases[b, kind] = forward
    act = torch.randn(64, 256, 4)  # every level's activation at batch 64 has this many elements
    cases["mish", "before"] = lambda: torch.nn.functional.mish(act)
    cases["mish", "fast"] = lambda: mish(act)
    # interleaved: every repeat runs every case once, so machine noise hits before and fast alike
    times = {key: [] for key in cases}
    for repeat in range(args.repeats + 3):
        for key, fn in cases.items():
            with torch.no_grad() if key[0] == "mish" else contextlib.nullcontext():
                t0 = time.perf_counter()
                fn()
                if repeat >= 3:
                    times[key].append(time.perf_counter() - t0)
    results = {key: statistics.median(v) for key, v in times.items()}
    rows = [("train step batch=32 H=32", "train"), ("denoise forward batch=1", 1)]
    rows.append(("denoise forward batch=64", 64))
    rows.append(("Mish, 65,536 elements", "mish"))
    for label, key in rows:
        before, fast = results[key, "before"], results[key, "fast"]
        print(
            f"{label:<26} {fast * 1e3:8.3f} ms  (before {before * 1e3:8.3f} ms: x{before / fast:.2f})"
        )
    train = results["train", "fast"] * 1e3
    print(f"target train step <= 85 ms: {train:.1f} ms ({'met' if train <= 85 else 'missed'})")


if __name__ == "__main__":
    main()
