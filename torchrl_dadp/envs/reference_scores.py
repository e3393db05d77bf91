"""Reference returns of this package's Maze2D / Multi2D evaluation envs.

D4RL's recipe (``scripts/reference_scores``) on our envs: ``ref_min`` is the
mean return of a uniform random policy, ``ref_max`` the mean return of the
noise-free waypoint controller that generated the data, each over 100
episodes. The measured values ship in ``torchrl_dadp/assets/maze2d_reference_scores.json``
and are registered with :func:`torchrl_dadp.data.normalized_score` as
``maze2d-<maze>-pointmaze`` and ``multi2d-<maze>-pointmaze``.

Recompute them with::

    python -m torchrl_dadp.envs.reference_scores --out torchrl_dadp/assets/maze2d_reference_scores.json
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from torchrl_dadp.envs.maze2d import make_maze2d_gym, maze_spec

__all__ = ["episode_returns", "compute_reference_scores", "reference_name"]


def reference_name(maze: str, multi_goal: bool = False) -> str:
    """The score name of a maze task, e.g. ``maze2d-umaze-pointmaze``."""
    return f"{'multi2d' if multi_goal else 'maze2d'}-{maze}-pointmaze"


def episode_returns(
    maze: str, policy: str, *, multi_goal: bool = False, episodes: int = 100, seed: int = 0
) -> np.ndarray:
    """Returns of ``episodes`` episodes of ``policy`` (``"random"`` or ``"controller"``)."""
    from torchrl_dadp.mazes import WaypointController

    if policy not in ("random", "controller"):
        raise ValueError(f"policy must be 'random' or 'controller', got {policy!r}")
    env = make_maze2d_gym(maze, multi_goal=multi_goal)
    env.action_space.seed(seed)
    rng = np.random.default_rng(seed)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        controller = WaypointController(maze_spec(maze), rng)
        total, done = 0.0, False
        while not done:
            if policy == "random":
                action = env.action_space.sample()
            else:
                state = obs["observation"]
                action, _ = controller(state[:2], state[2:], obs["desired_goal"])
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        returns.append(total)
    env.close()
    return np.asarray(returns)


def compute_reference_scores(
    maze: str, *, multi_goal: bool = False, episodes: int = 100, seed: int = 0
) -> dict:
    lo = episode_returns(maze, "random", multi_goal=multi_goal, episodes=episodes, seed=seed)
    hi = episode_returns(maze, "controller", multi_goal=multi_goal, episodes=episodes, seed=seed)
    return {
        "ref_min": float(lo.mean()),
        "ref_min_se": float(lo.std(ddof=1) / np.sqrt(len(lo))),
        "ref_max": float(hi.mean()),
        "ref_max_se": float(hi.std(ddof=1) / np.sqrt(len(hi))),
        "episodes": episodes,
        "seed": seed,
        "horizon": maze_spec(maze).horizon,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Measure Maze2D/Multi2D reference returns.")
    parser.add_argument("--out", required=True)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from torchrl_dadp.files import atomic_path

    table = {}
    for maze in ("umaze", "medium", "large"):
        for multi in (False, True):
            name = reference_name(maze, multi)
            table[name] = compute_reference_scores(
                maze, multi_goal=multi, episodes=args.episodes, seed=args.seed
            )
            print(f"{name}: min {table[name]['ref_min']:.2f}  max {table[name]['ref_max']:.2f}")
    with atomic_path(args.out, overwrite=True) as tmp:
        tmp.write_text(json.dumps(table, indent=1) + "\n")


if __name__ == "__main__":
    main()
