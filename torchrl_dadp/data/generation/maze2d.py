"""Maze2D datasets with D4RL's recipe, on gymnasium-robotics PointMaze v3.

D4RL's ``scripts/generation/generate_maze2d_datasets.py`` (maze2d-v1), re-done:

1. **Planner**: tabular hard Q-iteration on the maze grid (actions NOOP, UP,
   DOWN, LEFT, RIGHT; deterministic; reward 1 in the target cell; 50
   iterations, discount 0.99), then a greedy rollout of at most 100 grid steps
   gives the cells to visit.
2. **Waypoints**: each intermediate cell's nominal point minus U(0, 1)·0.2 per
   D4RL axis; the last waypoint is the exact target.
3. **PD controller**: ``a = 10·(waypoint − position) − 1·velocity``, clipped to
   [-1, 1]; the next waypoint once within 0.1 with a per-step displacement
   below 0.1; done at the target under the same thresholds.
4. **Noise**: ``a + N(0, 0.5²)``, clipped to [-1, 1] again.
5. **Goals**: a new random target (nominal point of a free cell, goal cell
   included, ± U(0.1)) when the controller is done or after 300 / 600 / 800
   steps without one, *without resetting the env*: one continuous stream.

Stored per step (D4RL keys): ``observations`` (x, y, vx, vy) and
``next_observations``, ``actions``, ``rewards`` relabelled against the fixed
evaluation goal (sparse: 1 within 0.5 of it after the step; or dense
``exp(−d)``), ``terminals`` (all False: the task never terminates),
``timeouts`` (True on the step after which the goal switches), ``infos/goal``
(the navigation target), ``infos/qpos``, ``infos/qvel``.

Deviations from D4RL, all deliberate:

* Simulator: MuJoCo ≥ 3 through gymnasium-robotics PointMaze v3, not
  mujoco-py; same physics constants. The frame is PointMaze's centred
  (x, y), not D4RL's (row, col): ``x = col + 0.5 − W/2``, ``y = H/2 − row − 0.5``
  at cell centres; D4RL's 0.2 nominal-point offset is kept (see
  :mod:`torchrl_dadp.mazes`), so every point keeps its place relative to
  the walls. Velocities rotate the same way.
* D4RL's goal-switch step repeats the previous observation (its loop skips
  ``s = ns``); here every observation is the true state, and
  ``next_observations`` are stored.
* The start state is D4RL's reset distribution (any free cell ± U(0.1),
  velocity N(0, 0.1²)) drawn with this generator's seeded RNG.
* Rewards use the position after the step (the env's reward convention).
"""

from __future__ import annotations

import numpy as np

from torchrl_dadp.mazes import MazeSpec, QIterationPlanner, WaypointController, maze_spec

__all__ = ["QIterationPlanner", "WaypointController", "generate_maze2d", "maze2d_episodes"]


def _random_target(spec: MazeSpec, rng: np.random.Generator) -> np.ndarray:
    cell = spec.free_cells[rng.integers(len(spec.free_cells))]
    return spec.nominal_point(cell) + rng.uniform(-0.1, 0.1, size=2)


def generate_maze2d(
    maze: str = "umaze",
    *,
    steps: int | None = None,
    seed: int = 0,
    noise_std: float = 0.5,
    reward_type: str = "sparse",
    goal_radius: float = 0.5,
    max_steps_per_goal: int | None = None,
    progress: bool = True,
) -> tuple[dict[str, np.ndarray], dict]:
    """Generate a Maze2D dataset (D4RL recipe, see the module docstring).

    Args:
        maze: ``"umaze"``, ``"medium"`` or ``"large"``.

    Keyword Args:
        steps: dataset size; defaults to D4RL's 1M / 2M / 4M.
        seed: seeds the start, targets, waypoint jitter and action noise;
            the same seed gives the same arrays.
        noise_std: Gaussian action noise. Defaults to ``0.5``.
        reward_type: ``"sparse"`` or ``"dense"``.
        max_steps_per_goal: defaults to the maze's horizon (300 / 600 / 800).

    Returns:
        ``(arrays, metadata)``: D4RL-format arrays and a metadata dict.
    """
    from tqdm.auto import tqdm

    from torchrl_dadp.envs.maze2d import make_point_maze

    spec = maze_spec(maze)
    steps = spec.dataset_steps if steps is None else int(steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive int, got {steps}")
    if reward_type not in ("sparse", "dense"):
        raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
    if noise_std < 0 or not np.isfinite(noise_std):
        raise ValueError(f"noise_std must be a finite non-negative float, got {noise_std}")
    max_steps_per_goal = max_steps_per_goal or spec.horizon
    rng = np.random.default_rng(seed)
    env = make_point_maze(spec)
    env.reset(seed=seed)
    point = env.unwrapped.point_env
    controller = WaypointController(spec, rng)

    start = _random_target(spec, rng)
    point.set_state(start, rng.normal(0.0, 0.1, size=2))
    target = _random_target(spec, rng)

    obs = np.empty((steps + 1, 4))
    actions = np.empty((steps, 2), dtype=np.float32)
    goals = np.empty((steps, 2))
    timeouts = np.zeros(steps, dtype=bool)
    obs[0] = np.concatenate([point.data.qpos, point.data.qvel])
    since_goal = 0
    for t in tqdm(
        range(steps), desc=f"maze2d-{maze}", unit="step", disable=not progress, mininterval=1.0
    ):
        position, velocity = obs[t, :2], obs[t, 2:]
        action, done = controller(position, velocity, target)
        action = np.clip(action + rng.normal(0.0, noise_std, size=2), -1.0, 1.0)
        actions[t] = action
        goals[t] = target
        next_obs, *_ = point.step(action)
        obs[t + 1] = next_obs
        since_goal += 1
        if done or since_goal >= max_steps_per_goal:
            timeouts[t] = True
            target = _random_target(spec, rng)
            since_goal = 0
    env.close()

    distance = np.linalg.norm(obs[1:, :2] - spec.eval_goal, axis=-1)
    rewards = (
        (distance <= goal_radius).astype(np.float32)
        if reward_type == "sparse"
        else np.exp(-distance).astype(np.float32)
    )
    arrays = {
        "observations": obs[:-1].astype(np.float32),
        "next_observations": obs[1:].astype(np.float32),
        "actions": actions,
        "rewards": rewards,
        "terminals": np.zeros(steps, dtype=bool),
        "timeouts": timeouts,
        "infos/goal": goals.astype(np.float32),
        "infos/qpos": obs[:-1, :2].astype(np.float32),
        "infos/qvel": obs[:-1, 2:].astype(np.float32),
    }
    metadata = {
        "generator": "torchrl_dadp.data.generation.maze2d (D4RL maze2d-v1 recipe)",
        "env_id": spec.env_id,
        "maze": maze,
        "seed": seed,
        "noise_std": noise_std,
        "steps": steps,
        "reward_type": reward_type,
        "goal_radius": goal_radius,
        "eval_goal_x": float(spec.eval_goal[0]),
        "eval_goal_y": float(spec.eval_goal[1]),
        "frame": "gymnasium-robotics PointMaze v3 (x, y), D4RL nominal offset (0.2, -0.2) kept",
    }
    return arrays, metadata


def maze2d_episodes(arrays: dict[str, np.ndarray]) -> list[dict]:
    """Split a generated stream at goal switches into Minari episode buffers (``T + 1`` observations)."""
    ends = np.flatnonzero(arrays["timeouts"] | arrays["terminals"])
    n = len(arrays["actions"])
    if len(ends) == 0 or ends[-1] != n - 1:
        ends = np.append(ends, n - 1)
    episodes = []
    start = 0
    for end in ends:
        sl = slice(start, end + 1)
        obs = np.concatenate(
            [arrays["observations"][sl], arrays["next_observations"][end : end + 1]]
        )
        goal = arrays["infos/goal"][sl]
        episodes.append(
            {
                "observations": obs.astype(np.float64),
                "actions": arrays["actions"][sl],
                "rewards": arrays["rewards"][sl],
                "terminations": arrays["terminals"][sl],
                "truncations": np.eye(1, end + 1 - start, end - start, dtype=bool)[0],
                "infos": {
                    "goal": np.concatenate([goal, goal[-1:]]),
                    "qpos": obs[:, :2],
                    "qvel": obs[:, 2:],
                },
            }
        )
        start = end + 1
    return episodes
