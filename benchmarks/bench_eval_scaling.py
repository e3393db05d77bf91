"""Evaluation sharded over processes: episodes per second with 1, 2, ... workers.

    python benchmarks/bench_eval_scaling.py [--workers 1 2] [--episodes 8] [--threads 1]

``evaluate_policy(make_env, planner, num_workers=k)`` steps a TorchRL ``ParallelEnv(k)`` of
PointMaze U-Maze envs; the DADP-F planner (U-Net dim 32 (1, 2, 4), H 64, N 20, replanning every 8
steps) plans for the k workers in one batched call. Prints wall-clock episodes/s per k (median of
``--repeats``) and the speed-up over one worker; linear scaling is k.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import torch

from torchrl_dadp.envs import evaluate_policy, make_maze2d_env
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    layout = TransitionLayout(4, 2)
    model = TrajectoryDiffusion(TemporalUnet(6, dim=32, dim_mults=(1, 2, 4)), layout, num_steps=20)
    energy = DynamicsEnergy(ForwardDynamicsVAE(4, 2), layout)
    guide, _ = make_guide("dadp-f", forward_energy=energy, beta=0.1)
    make_env = functools.partial(make_maze2d_env, "umaze", max_episode_steps=args.max_steps)
    rates = {}
    for k in args.workers:
        times = []
        for _ in range(args.repeats):
            planner = DADPPlanner(
                model,
                horizon=64,
                guide=guide,
                num_candidates=1,
                replan_every=8,
                action_mode="follow",
                goal_key="desired_goal",
            )
            t0 = time.perf_counter()
            evaluate_policy(
                make_env if k > 1 else make_env(),
                planner,
                num_episodes=args.episodes,
                max_steps=args.max_steps,
                score_name="maze2d-umaze-pointmaze",
                num_workers=k,
            )
            times.append(time.perf_counter() - t0)
        rates[k] = args.episodes / statistics.median(times)
        print(f"workers={k}: {rates[k]:.3f} episodes/s (median of {args.repeats})")
    base = rates[args.workers[0]]
    for k in args.workers[1:]:
        print(
            f"speed-up {k} workers / {args.workers[0]}: {rates[k] / base:.2f} (linear: {k / args.workers[0]:.0f})"
        )


if __name__ == "__main__":
    main()
