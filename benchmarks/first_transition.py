"""Where a plan's first-transition inconsistency comes from: the conditioning, or evaluation states?

    python benchmarks/first_transition.py [--source pretrained:maze2d-umaze] \
        [--data datasets/maze2d-umaze-200000-seed0.hdf5] [--states 64] [--seed 100]

Plans (the unaligned planner, one candidate each, the same sampling noise for every set) from
sets of start states: training windows with the training conditioning (the window's own s_0 and
s_{H−1}, velocity included, as the model was trained), states of the training data with the
data's goal at rest as s_{H−1}, states the planner itself visited in evaluation
episodes (``--seed``: the validation episodes), and the same evaluation states with their velocity
set to 0, and states at rest 0.28 from the goal. For each set it prints the simulator's error of the first planned transition and of the
middle ones (normalized units, :func:`~torchrl_dadp.envs.check_plans`), split into position and
velocity entries, the mean speed of the start states, the planned position jump s_0 → s_1 and the
farthest planned position from s_0 (raw units; the agent moves about 0.03 a step). A first transition as wrong from data
states as from evaluation states means the model does not condition s_1 on s_0 (not a shift of the
state distribution).
"""

from __future__ import annotations

import argparse
import functools

import h5py
import numpy as np
import torch

from torchrl_dadp import load_planner
from torchrl_dadp.data import load_offline_dataset
from torchrl_dadp.envs import MAZES, EvalTask, evaluate_batched, make_simulator
from torchrl_dadp.pretrained import read_pretrained


def _errors(planner, simulator, plans):
    """Per-transition simulator error ``[P, H-1, obs_dim]`` (normalized units, squared)."""
    layout = planner.layout
    obs, act = layout.unpack(plans.double())
    reached = np.empty(obs[:, 1:].shape)
    for i in range(obs.shape[0]):
        for t in range(obs.shape[1] - 1):
            reached[i, t] = simulator.step(obs[i, t].numpy(), act[i, t].numpy())
    norm = planner.normalization["observation"].normalize
    diff = norm(torch.as_tensor(reached, dtype=torch.float32)) - norm(obs[:, 1:].float())
    return diff.pow(2)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="pretrained:maze2d-umaze")
    parser.add_argument("--data", default="datasets/maze2d-umaze-200000-seed0.hdf5")
    parser.add_argument("--states", type=int, default=64)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    task = EvalTask(**read_pretrained(args.source).card["task"])
    planner = load_planner(args.source, "diffuser", action_spec=task.make_env(None).action_spec)
    simulator = make_simulator(task.kind, task.name)
    g = torch.Generator().manual_seed(args.seed)
    with h5py.File(args.data, "r") as f:
        observations = torch.as_tensor(f["observations"][:], dtype=torch.float32)
        goals = torch.as_tensor(f["infos/goal"][:], dtype=torch.float32)
    rows = torch.randint(len(observations), (args.states,), generator=g)
    maze = MAZES[task.name]
    buffer = load_offline_dataset(
        args.data, horizon=planner.horizon, maze2d_goal=maze.eval_goal, maze=task.name
    )
    with torch.random.fork_rng():
        torch.manual_seed(args.seed)
        windows = buffer.sample(args.states)["observation"].float()
    torch.manual_seed(args.seed)
    _, rollout = evaluate_batched(
        functools.partial(task.make_env, None),
        planner,
        num_episodes=8,
        max_steps=task.max_steps,
        score_name=task.score_name,
        seed=args.seed,
    )
    visited = rollout["observation"].reshape(-1, 4)
    goal = rollout["desired_goal"].reshape(-1, 2)
    pick = torch.randint(len(visited), (args.states,), generator=g)
    still = visited[pick].clone()
    still[:, 2:] = 0.0
    near = torch.cat([goal[pick] + 0.2, torch.zeros(args.states, 2)], -1)  # at rest by the goal
    sets = {
        "training windows (own s_0, s_H-1)": (windows[:, 0], windows[:, -1]),
        "training states, data's goal": (observations[rows], goals[rows]),
        "evaluation episodes": (visited[pick], goal[pick]),
        "evaluation, velocity 0": (still, goal[pick]),
        "0.28 from the goal, at rest": (near, goal[pick]),
    }
    print(
        "| start states | speed of s_0 | first transition (pos / vel) "
        "| middle, per transition (pos / vel) | ‖p_1 − p_0‖ | farthest planned point from s_0 |"
    )
    print("|---|---|---|---|---|---|")
    for name, (obs, goal_xy) in sets.items():
        torch.manual_seed(args.seed)  # the same sampling noise for every set
        plans = planner.proposal(obs, goal_xy)
        err = _errors(planner, simulator, plans)
        first, middle = err[:, 0], err[:, 1:-1]
        speed = obs[:, 2:].norm(dim=-1).mean()
        positions = planner.layout.unpack(plans)[0][..., :2]
        jump = (positions[:, 1] - positions[:, 0]).norm(dim=-1).mean()
        far = (positions - positions[:, :1]).norm(dim=-1).max(-1).values.mean()
        print(
            f"| {name} | {speed:.2f} | {first[:, :2].sum(-1).mean():.3f} / {first[:, 2:].sum(-1).mean():.3f} "
            f"| {middle[..., :2].sum(-1).mean():.4f} / {middle[..., 2:].sum(-1).mean():.4f} "
            f"| {jump:.3f} | {far:.2f} |"
        )
    simulator.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
