"""Generator benchmark: Maze2D steps per second and SAC-policy rollout steps per second.

    python benchmarks/bench_generation.py [--maze-steps 1000000] [--rollout-steps 20000]

Targets (2 CPU cores): 1M Maze2D steps in <= 10 minutes; policy rollouts >= 2000 steps/s.
The rollout uses a SAC actor of the package's architecture (11 -> 256 -> 256 -> 6, tanh-Gaussian)
on Hopper-v5 with 16 envs side by side and one batched forward per step.
"""

from __future__ import annotations

import argparse
import time

import torch

from torchrl_dadp.data.generation.locomotion import make_sac_actor, rollout_episodes
from torchrl_dadp.data.generation.maze2d import generate_maze2d


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--maze-steps", type=int, default=1_000_000)
    parser.add_argument("--rollout-steps", type=int, default=20_000)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    t0 = time.perf_counter()
    arrays, _ = generate_maze2d("umaze", steps=args.maze_steps, seed=0, progress=False)
    maze_s = time.perf_counter() - t0
    per_million = maze_s * 1e6 / args.maze_steps
    print(
        f"maze2d-umaze {args.maze_steps:,} steps in {maze_s:.1f} s ({args.maze_steps / maze_s:,.0f} steps/s); "
        f"1M steps {per_million / 60:.2f} min (target 10 min; ratio to target {per_million / 600:.2f}); "
        f"goal switches every {len(arrays['timeouts']) / arrays['timeouts'].sum():.1f} steps"
    )

    actor = make_sac_actor(11, 3)
    for policy, name in ((None, "uniform random"), (actor, "SAC actor")):
        t0 = time.perf_counter()
        rollout_episodes("Hopper-v5", policy, steps=args.rollout_steps, seed=0, progress=False)
        rate = args.rollout_steps / (time.perf_counter() - t0)
        print(
            f"Hopper-v5 rollouts, {name}: {rate:,.0f} steps/s (target 2000; ratio {rate / 2000:.2f})"
        )


if __name__ == "__main__":
    main()
