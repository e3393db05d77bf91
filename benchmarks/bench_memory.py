"""Long evaluation: resident memory over 100 planner episodes on Maze2D U-Maze, and leaked temp files.

    python benchmarks/bench_memory.py [--episodes 100] [--max-steps 300]

A DADP-F planner (small U-Net, forward VAE; weights untrained: memory does not depend on them)
replans every 32 steps through ``env.rollout`` on one reused PointMaze env, as the evaluation
does. Prints the resident set size (from /proc) after episodes 1, 10 and 100, their ratio, and
whether any PointMaze XML file was left in the temp folder.
"""

from __future__ import annotations

import argparse
import glob
import os
import tempfile

import torch

from torchrl_dadp.envs import make_maze2d_env
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
)


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    xml = os.path.join(tempfile.gettempdir(), "ant_maze*.xml")
    before = set(glob.glob(xml))
    layout = TransitionLayout(4, 2)
    model = TrajectoryDiffusion(TemporalUnet(6, dim=16, dim_mults=(1, 2, 4)), layout, num_steps=10)
    energy = DynamicsEnergy(ForwardDynamicsVAE(4, 2, hidden_dim=64, latent_dim=8), layout)
    guide, _ = make_guide("dadp-f", forward_energy=energy, beta=0.1)
    planner = DADPPlanner(
        model,
        horizon=64,
        guide=guide,
        num_candidates=1,
        replan_every=32,
        action_mode="follow",
        goal_key="desired_goal",
    )
    env = make_maze2d_env("umaze", seed=0)
    env.append_transform(planner.make_tensordict_primer())
    marks = {}
    for episode in range(1, args.episodes + 1):
        env.rollout(args.max_steps, policy=planner)
        if episode in (1, 10, args.episodes):
            marks[episode] = rss_mb()
            print(f"after episode {episode:4d}: RSS {marks[episode]:.1f} MB")
    env.close()
    left = set(glob.glob(xml)) - before
    print(f"RSS ratio episode {args.episodes} / episode 10: {marks[args.episodes] / marks[10]:.3f}")
    print(f"PointMaze XML files left in {tempfile.gettempdir()}: {len(left)}")


if __name__ == "__main__":
    main()
