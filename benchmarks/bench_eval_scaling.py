"""Evaluation sharded over processes: episodes per second with 1, 2, ... workers.

    python benchmarks/bench_eval_scaling.py [--workers 1 2] [--episodes 8]

Two ways, both TorchRL machinery, DADP-F planner (U-Net dim 32 (1, 2, 4), H 64, N 20, replanning
every 8 steps) on PointMaze U-Maze, one torch thread per planner:

* ``sharded``: ``evaluate_policy_sharded`` -- k ``Evaluator(backend="process")`` workers, each with
  its own env and planner;
* ``batched``: ``evaluate_policy(..., num_workers=k)`` -- one planner for a ``ParallelEnv(k)``.

Prints wall-clock episodes/s (median of ``--repeats``) and speed-ups over one worker (linear: k).
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time

import torch

from torchrl_dadp.envs import evaluate_policy, evaluate_policy_sharded, make_maze2d_env
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
)


def make_planner(env=None):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    layout = TransitionLayout(4, 2)
    model = TrajectoryDiffusion(TemporalUnet(6, dim=32, dim_mults=(1, 2, 4)), layout, num_steps=20)
    energy = DynamicsEnergy(ForwardDynamicsVAE(4, 2), layout)
    guide, _ = make_guide("dadp-f", forward_energy=energy, beta=0.1)
    return DADPPlanner(
        model,
        horizon=64,
        guide=guide,
        num_candidates=1,
        replan_every=8,
        action_mode="follow",
        goal_key="desired_goal",
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    make_env = functools.partial(make_maze2d_env, "umaze", max_episode_steps=args.max_steps)
    for way in ("sharded", "batched"):
        rates = {}
        for k in args.workers:
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                if way == "sharded":
                    evaluate_policy_sharded(
                        make_env,
                        make_planner,
                        num_workers=k,
                        num_episodes=args.episodes,
                        score_name="maze2d-umaze-pointmaze",
                    )
                else:
                    evaluate_policy(
                        make_env if k > 1 else make_env(),
                        make_planner(),
                        num_episodes=args.episodes,
                        max_steps=args.max_steps,
                        score_name="maze2d-umaze-pointmaze",
                        num_workers=k,
                    )
                times.append(time.perf_counter() - t0)
            rates[k] = args.episodes / statistics.median(times)
            print(f"{way} workers={k}: {rates[k]:.3f} episodes/s")
        base = rates[args.workers[0]]
        for k in args.workers[1:]:
            print(
                f"{way} speed-up {k} / {args.workers[0]} workers: {rates[k] / base:.2f} (linear {k / args.workers[0]:.0f})"
            )


if __name__ == "__main__":
    main()
