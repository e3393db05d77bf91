"""Batched evaluation (one denoiser batch for every episode) against one episode after the other.

    python benchmarks/bench_eval_batched.py [--episodes 20] [--repeats 3]

The main job's planner shape on PointMaze U-Maze (U-Net dim 16 (1, 4, 8), H 128, N 32 DDPM steps,
DADP-F guidance, replanning every 32 steps, path following; untrained weights: the cost of a plan
does not depend on them), two torch threads, the same episodes both ways:

* ``sequential``: :func:`~torchrl_dadp.envs.evaluate_policy` (TorchRL's ``Evaluator``, one env);
* ``batched``: :func:`~torchrl_dadp.envs.evaluate_batched` (a ``SerialEnv`` of all episodes; the
  planner plans for every env that replans in one batch).

Prints the wall-clock seconds (median of ``--repeats``, the two ways interleaved) and the ratio.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import torch

from torchrl_dadp.envs import EvalTask, evaluate_batched, evaluate_policy
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
)


def make_planner(horizon: int, dim: int) -> DADPPlanner:
    torch.manual_seed(0)
    layout = TransitionLayout(4, 2)
    net = TemporalUnet(6, dim=dim, dim_mults=(1, 4, 8))
    model = TrajectoryDiffusion(
        net, layout, num_steps=32, prediction_type="sample", clip_denoised=True
    )
    guide, _ = make_guide(
        "dadp-f", forward_energy=DynamicsEnergy(ForwardDynamicsVAE(4, 2), layout), beta=0.1
    )
    return DADPPlanner(
        model.eval(),
        horizon=horizon,
        guide=guide,
        num_candidates=1,
        replan_every=32,
        action_mode="follow",
        goal_key="desired_goal",
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--horizon", type=int, default=128)
    parser.add_argument("--dim", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(2)
    task = EvalTask("maze2d", "umaze")
    kwargs = dict(
        num_episodes=args.episodes, max_steps=args.max_steps, score_name=task.score_name, seed=0
    )
    times = {"sequential": [], "batched": []}
    for _ in range(args.repeats):
        for way in times:
            planner = make_planner(args.horizon, args.dim)
            start = time.perf_counter()
            if way == "sequential":
                env = task.make_env()
                evaluate_policy(env, planner, **kwargs)
                env.close()
            else:
                evaluate_batched(functools.partial(task.make_env, None), planner, **kwargs)
            times[way].append(time.perf_counter() - start)
    med = {way: statistics.median(t) for way, t in times.items()}
    for way, t in med.items():
        print(f"{way}: {t:.1f} s for {args.episodes} episodes of {args.max_steps} steps")
    print(
        f"batched / sequential wall clock: {med['batched'] / med['sequential']:.3f} "
        f"(x{med['sequential'] / med['batched']:.2f} faster)"
    )


if __name__ == "__main__":
    main()
