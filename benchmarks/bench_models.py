"""Model benchmark: diffusion train step and denoiser forward at Hopper dimensions.

    python benchmarks/bench_models.py [--repeats 15] [--threads 2]

Hopper dims: observation 11 + action 3 (transition 14), horizon 32, TemporalUnet(dim=32,
dim_mults=(1, 2, 4, 8)) = 3,956,302 parameters, 20 diffusion steps. Prints medians over
``--repeats`` timed calls after 3 warm-ups:

* train step: DiffusionLoss forward + backward + Adam step + EMA SoftUpdate, batch 32;
* one denoising forward (no grad) at batch 1 and 64.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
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
    model = TrajectoryDiffusion(TemporalUnet(14), layout, num_steps=20)
    loss = DiffusionLoss(model, action_weight=10.0)
    ema = SoftUpdate(loss, eps=0.995)
    opt = make_adam(loss.parameters(), lr=2e-4)
    batch = TensorDict(
        {"observation": torch.randn(32, 32, 11), "action": torch.randn(32, 32, 3)}, [32, 32]
    )

    def train_step():
        out = loss(batch)
        opt.zero_grad()
        out["loss_diffusion"].backward()
        opt.step()
        ema.step()

    train = timed(train_step, args.repeats)
    print(f"params {sum(p.numel() for p in model.parameters()):,}")
    print(f"train step batch=32 H=32      {train * 1e3:7.1f} ms")
    for b in (1, 64):
        x = torch.randn(b, 32, 14)
        t = torch.full((b,), 10)
        with torch.no_grad():
            fwd = timed(lambda x=x, t=t: model(x, t), args.repeats)
        print(f"denoise forward batch={b:<3d}     {fwd * 1e3:7.1f} ms")


if __name__ == "__main__":
    main()
