"""Maze2D on gymnasium-robotics PointMaze v3, with D4RL maze2d-v1's task and geometry.

PointMaze v3 uses D4RL's layouts and point-mass physics (dt 0.01, damping 1,
gear 100, velocity clip ±5) in a centred frame: cell ``(row, col)`` has its
centre at ``x = col + 0.5 − W/2``, ``y = H/2 − row − 0.5``. D4RL's mujoco-py
model has a quirk: its integer "cell" points sit 0.2 off the true cell centre
towards +row/+col. This module keeps D4RL's geometry relative to the walls by
placing D4RL's *nominal* point of a cell at ``centre + (0.2, −0.2)``
(+col = +x, +row = −y) — targets, resets, waypoints and the evaluation goal
all use it, so a Maze2D task here is D4RL's, wall for wall.

:class:`Maze2DTask` (a Gymnasium wrapper) turns PointMaze into D4RL's task:

* **Single task** (``maze2d-*``): the goal is the nominal point of the fixed
  D4RL goal cell (U-Maze (1, 1), Medium (6, 6), Large (7, 9)), no noise.
* **Multi2D** (``multi_goal=True``): a new goal per episode, the nominal point
  of a random free cell ± U(0.1) (Diffuser's ``env.set_target()``).
* Starts anywhere free (D4RL's ``reset_model``: any free cell, the goal cell
  included, ± U(0.1), velocity N(0, 0.1²)); sparse reward 1 within 0.5 of the
  goal (D4RL's radius; PointMaze uses 0.45), or dense ``exp(−d)``; never
  terminates; episodes last 300 / 600 / 800 steps.
* ``info["success"]`` is a numpy bool (PointMaze's Python bool breaks
  TorchRL's info reader), and PointMaze's leftover ``/tmp/ant_maze*.xml`` is
  deleted as soon as the model is loaded.
"""

from __future__ import annotations

import os
from typing import Literal

import gymnasium as gym
import numpy as np

from torchrl_dadp.mazes import (
    D4RL_OFFSET,
    MAZES,
    MazeSpec,
    d4rl_maze2d_to_pointmaze,
    maze2d_frame_of,
    maze_spec,
)

__all__ = [
    "MazeSpec",
    "MAZES",
    "Maze2DTask",
    "make_maze2d_gym",
    "make_maze2d_env",
    "maze_spec",
    "D4RL_OFFSET",
    "d4rl_maze2d_to_pointmaze",
    "maze2d_frame_of",
    "make_point_maze",
]


def import_gymnasium_robotics():
    """``import gymnasium_robotics`` (it registers PointMaze) without its import-time notice about
    the unrelated AdroitHand reward change (printed to stderr by some versions); anything else it
    prints is passed on."""
    import contextlib
    import io
    import sys

    if "gymnasium_robotics" in sys.modules:
        return sys.modules["gymnasium_robotics"]
    captured = io.StringIO()
    with contextlib.redirect_stderr(captured):
        import gymnasium_robotics
    for line in captured.getvalue().splitlines():
        if "AdroitHand" not in line:
            print(line, file=sys.stderr)
    return gymnasium_robotics


def make_point_maze(spec: MazeSpec, **kwargs) -> gym.Env:
    """``gym.make`` PointMaze on ``spec``'s layout, deleting the XML file it leaves in /tmp."""
    import_gymnasium_robotics()  # registers PointMaze

    env = gym.make(
        spec.env_id,
        maze_map=spec.gym_map(),
        continuing_task=True,
        reset_target=False,
        max_episode_steps=None,
        **kwargs,
    )
    leftover = getattr(env.unwrapped, "tmp_xml_file_path", None)
    if leftover and os.path.exists(leftover):
        os.remove(leftover)
    return env


class Maze2DTask(gym.Wrapper):
    """D4RL's Maze2D task on PointMaze v3 (see the module docstring).

    Observations stay PointMaze's dict: ``observation`` (x, y, vx, vy),
    ``achieved_goal`` (x, y) and ``desired_goal`` (the task's goal).
    """

    def __init__(
        self,
        spec: MazeSpec,
        *,
        multi_goal: bool = False,
        reward_type: Literal["sparse", "dense"] = "sparse",
        goal_radius: float = 0.5,
        render_mode: str | None = None,
    ):
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        super().__init__(make_point_maze(spec, render_mode=render_mode))
        self.spec_maze = spec
        self.multi_goal = multi_goal
        self.reward_type = reward_type
        self.goal_radius = goal_radius
        self.goal = spec.eval_goal.copy()

    @property
    def point_env(self):
        """gymnasium-robotics' inner point-mass env (its ``set_state``)."""
        return self.env.unwrapped.point_env

    def _sample_cell_point(self, rng: np.random.Generator) -> np.ndarray:
        cell = self.spec_maze.free_cells[rng.integers(len(self.spec_maze.free_cells))]
        return self.spec_maze.nominal_point(cell) + rng.uniform(-0.1, 0.1, size=2)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Gymnasium's ``reset``: a start cell drawn as D4RL's, the observation and ``success``."""
        self.env.reset(seed=seed)
        rng = self.env.unwrapped.np_random
        options = options or {}
        if "goal" in options:
            self.goal = np.asarray(options["goal"], dtype=np.float64)
        elif self.multi_goal:
            self.goal = self._sample_cell_point(rng)
        else:
            self.goal = self.spec_maze.eval_goal.copy()
        start = options.get("start")
        qpos = (
            np.asarray(start, dtype=np.float64)
            if start is not None
            else self._sample_cell_point(rng)
        )
        qvel = rng.normal(0.0, 0.1, size=2)
        unwrapped = self.env.unwrapped
        unwrapped.goal = self.goal.copy()
        unwrapped.update_target_site_pos()
        self.point_env.set_state(qpos, qvel)
        obs = self._obs()
        return obs, {"success": np.asarray(self._distance(obs) <= self.goal_radius)}

    def _obs(self) -> dict:
        point = np.concatenate([self.point_env.data.qpos, self.point_env.data.qvel]).ravel()
        return {
            "observation": point.copy(),
            "achieved_goal": point[:2].copy(),
            "desired_goal": self.goal.copy(),
        }

    def _distance(self, obs) -> float:
        return float(np.linalg.norm(obs["achieved_goal"] - self.goal))

    def step(self, action):
        """Gymnasium's ``step``: PointMaze's step, the reward and ``success`` by the goal radius."""
        _, _, _, truncated, info = self.env.step(action)
        obs = self._obs()
        obs["desired_goal"] = self.goal.copy()
        d = self._distance(obs)
        reward = float(d <= self.goal_radius) if self.reward_type == "sparse" else float(np.exp(-d))
        info = {"success": np.asarray(d <= self.goal_radius)}
        return obs, reward, False, truncated, info


def make_maze2d_gym(
    maze: str = "umaze",
    *,
    multi_goal: bool = False,
    reward_type: Literal["sparse", "dense"] = "sparse",
    max_episode_steps: int | None = None,
    render_mode: str | None = None,
) -> gym.Env:
    """The Gymnasium Maze2D env, time-limited to D4RL's horizon (300 / 600 / 800)."""
    spec = maze_spec(maze)
    env = Maze2DTask(spec, multi_goal=multi_goal, reward_type=reward_type, render_mode=render_mode)
    return gym.wrappers.TimeLimit(env, max_episode_steps or spec.horizon)


def make_maze2d_env(
    maze: str = "umaze",
    *,
    multi_goal: bool = False,
    reward_type: Literal["sparse", "dense"] = "sparse",
    max_episode_steps: int | None = None,
    seed: int | None = None,
    device="cpu",
):
    """A TorchRL env for Maze2D (single task) or Multi2D (``multi_goal=True``).

    Keys: ``observation`` (x, y, vx, vy), ``achieved_goal``, ``desired_goal``
    (the goal, also in Multi2D), ``("next", "success")`` (a bool of shape ``[]`` per step, where
    TorchRL's ``done`` has ``[1]``: it is read from the env's ``info``), ``step_count`` and
    ``episode_reward``; float32 throughout.

    Examples:
        >>> env = make_maze2d_env("umaze", seed=0)
        >>> td = env.rollout(5)
        >>> td["observation"].shape, td["next", "success"].dtype
        (torch.Size([5, 4]), torch.bool)
        >>> env.close()
    """
    import torch

    from torchrl_dadp.envs.simulator import check_simulator

    check_simulator()
    from torchrl.data import Unbounded
    from torchrl.envs import (
        Compose,
        DoubleToFloat,
        GymWrapper,
        InitTracker,
        RewardSum,
        StepCounter,
        TransformedEnv,
    )
    from torchrl.envs.libs.gym import default_info_dict_reader

    base = GymWrapper(
        make_maze2d_gym(
            maze,
            multi_goal=multi_goal,
            reward_type=reward_type,
            max_episode_steps=max_episode_steps,
        ),
        device=device,
    )
    # a bool of shape [] per step (the reader would infer float32 from its first value's spec)
    success = Unbounded(shape=(), dtype=torch.bool, device=base.device)
    base.set_info_dict_reader(default_info_dict_reader(["success"], spec=[success]))
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), InitTracker(), RewardSum()))
    if seed is not None:
        env.set_seed(seed)
    return env
