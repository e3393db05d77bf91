"""bfloat16 autocast for training: the main job's diffusion train step in float32 and under autocast.

    python benchmarks/bench_autocast.py [--repeats 9] [--threads 2]

The U-Maze main job's network (TemporalUnet width 16, dim_mults (1, 4, 8), transition 6, H 128,
N 32, tau^0 prediction) at batch 32, one training step as ``make_offline_trainer`` runs it
(``autocast_dtype=torch.bfloat16``: the forward under ``torch.autocast("cpu", torch.bfloat16)``,
the backward and fused Adam in float32). The two cases are interleaved within each repeat;
prints the medians and the ratio. ``--dim 32`` measures the width-32 network of the earlier CPU recipe.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch
from tensordict import TensorDict

from torchrl_dadp.modules import TemporalUnet, TrajectoryDiffusion, TransitionLayout
from torchrl_dadp.objectives import DiffusionLoss
from torchrl_dadp.trainers import make_adam


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dim", type=int, default=16)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    layout = TransitionLayout(4, 2)
    net = TemporalUnet(6, dim=args.dim, dim_mults=(1, 4, 8))
    model = TrajectoryDiffusion(
        net, layout, num_steps=32, prediction_type="sample", clip_denoised=True
    )
    loss = DiffusionLoss(model, action_weight=1.0, condition_on_goal=True)
    opt = make_adam([p for p in loss.parameters() if p.requires_grad], 2e-4)
    batch = TensorDict(
        {"observation": torch.randn(32, 128, 4), "action": torch.randn(32, 128, 2)}, [32, 128]
    )

    def step(autocast: bool) -> float:
        ctx = torch.autocast("cpu", dtype=torch.bfloat16) if autocast else contextlib.nullcontext()
        t0 = time.perf_counter()
        with ctx:
            value = loss(batch)["loss_diffusion"]
        value.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        return time.perf_counter() - t0

    for _ in range(3):
        step(False), step(True)
    times = {"float32": [], "bfloat16 autocast": []}
    for _ in range(args.repeats):
        times["float32"].append(step(False))
        times["bfloat16 autocast"].append(step(True))
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        print(f"train step, width {args.dim}, batch 32, H 128, {k}: {1000 * v:.1f} ms")
    print(f"autocast / float32: {med['bfloat16 autocast'] / med['float32']:.3f}")


if __name__ == "__main__":
    main()
