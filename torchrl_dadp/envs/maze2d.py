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
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import gymnasium as gym
import numpy as np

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
]

#: Offset of D4RL's nominal cell point from the true cell centre, in PointMaze's (x, y).
D4RL_OFFSET = np.array([0.2, -0.2])


def maze2d_frame_of(arrays: Mapping[str, np.ndarray]) -> str:
    """``"d4rl"`` or ``"pointmaze"``: the frame of a Maze2D dataset's positions.

    D4RL's maze2d files (mujoco-py) have x = row and y = column of the maze, both at least
    about 0.5 (the outer walls are cells 0 and the last); PointMaze's frame is centred on
    the maze, so its positions reach negative values in every maze.
    """
    obs = np.asarray(arrays["observations"])
    return "d4rl" if float(obs[:, :2].min()) > 0.0 else "pointmaze"


def d4rl_maze2d_to_pointmaze(arrays: Mapping[str, np.ndarray], maze: str) -> dict[str, np.ndarray]:
    """D4RL maze2d arrays (its (row, col) frame) in this package's PointMaze frame.

    D4RL's observation (x_d, y_d) has x_d along the rows and y_d along the columns, and its
    walls sit 0.2 off its integer points (``../datasets.md`` §1): the true centre of cell
    ``(r, c)`` is ``(r − 0.2, c − 0.2)``. Here that centre is ``(c + 0.5 − W/2, H/2 − r − 0.5)``,
    so ``x = y_d + 0.2 + 0.5 − W/2``, ``y = H/2 − (x_d + 0.2) − 0.5``, velocities and the two
    force axes alike ``(v_x, v_y) = (v_y_d, −v_x_d)``. D4RL's integer point ``(r, c)`` lands on
    :meth:`MazeSpec.nominal_point` (centre + ``D4RL_OFFSET``), walls on walls. Positions in
    ``observations``, ``next_observations``, ``infos/goal`` and ``infos/qpos``, velocities in
    ``infos/qvel`` are converted; other entries are kept.

    Examples:
        >>> spec = MAZES["umaze"]
        >>> arrays = {"observations": np.array([[1.0, 1.0, 0.5, 0.0]]), "actions": np.array([[1.0, 0.0]])}
        >>> out = d4rl_maze2d_to_pointmaze(arrays, "umaze")
        >>> np.allclose(out["observations"][0, :2], spec.nominal_point((1, 1))), out["observations"][0, 2:].tolist()
        (True, [0.0, -0.5])
        >>> out["actions"].tolist()
        [[0.0, -1.0]]
    """
    spec = MAZES[maze]
    rows, cols = spec.shape

    def position(p):
        p = np.asarray(p, dtype=np.float64)
        x = p[..., 1] + 0.2 + 0.5 - cols / 2
        y = rows / 2 - (p[..., 0] + 0.2) - 0.5
        return np.stack([x, y], -1)

    def rotate(v):
        v = np.asarray(v, dtype=np.float64)
        return np.stack([v[..., 1], -v[..., 0]], -1)

    out = dict(arrays)
    for key in ("observations", "next_observations"):
        if key in arrays:
            obs = np.asarray(arrays[key])
            converted = np.concatenate([position(obs[:, :2]), rotate(obs[:, 2:4]), obs[:, 4:]], -1)
            out[key] = converted.astype(obs.dtype)
    out["actions"] = rotate(arrays["actions"]).astype(np.asarray(arrays["actions"]).dtype)
    for key, convert in (
        ("infos/goal", position),
        ("infos/qpos", position),
        ("infos/qvel", rotate),
    ):
        if key in arrays:
            out[key] = convert(arrays[key]).astype(np.asarray(arrays[key]).dtype)
    return out


@dataclass(frozen=True)
class MazeSpec:
    """A D4RL maze: layout, evaluation goal cell, episode horizon, default dataset size."""

    name: str
    env_id: str
    layout: tuple[str, ...]
    goal_cell: tuple[int, int]
    horizon: int
    dataset_steps: int

    @cached_property
    def walls(self) -> np.ndarray:
        """Boolean ``[rows, cols]`` grid, True on walls."""
        return np.array([[ch == "#" for ch in row] for row in self.layout])

    @cached_property
    def free_cells(self) -> np.ndarray:
        """``[n, 2]`` (row, col) of the free cells, goal cell included, in row-major order."""
        return np.argwhere(~self.walls)

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape

    def cell_centre(self, cells) -> np.ndarray:
        """PointMaze (x, y) of cell centres; ``cells`` is ``[..., 2]`` (row, col)."""
        cells = np.asarray(cells, dtype=np.float64)
        rows, cols = self.shape
        x = cells[..., 1] + 0.5 - cols / 2
        y = rows / 2 - cells[..., 0] - 0.5
        return np.stack([x, y], -1)

    def nominal_point(self, cells) -> np.ndarray:
        """D4RL's integer point of ``cells`` in PointMaze (x, y): centre + ``D4RL_OFFSET``."""
        return self.cell_centre(cells) + D4RL_OFFSET

    def nominal_cell(self, xy) -> np.ndarray:
        """The cell whose nominal point is nearest (D4RL's ``np.round`` of a position)."""
        xy = np.asarray(xy, dtype=np.float64) - D4RL_OFFSET
        rows, cols = self.shape
        col = np.round(xy[..., 0] - 0.5 + cols / 2)
        row = np.round(rows / 2 - 0.5 - xy[..., 1])
        return np.stack([row, col], -1).astype(np.int64)

    def containing_cell(self, xy) -> np.ndarray:
        """The cell whose square contains ``xy`` (for wall checks)."""
        xy = np.asarray(xy, dtype=np.float64)
        rows, cols = self.shape
        col = np.floor(xy[..., 0] + cols / 2)
        row = np.floor(rows / 2 - xy[..., 1])
        return np.stack([row, col], -1).astype(np.int64)

    def in_wall(self, xy) -> np.ndarray:
        """True where a position lies inside a wall cell (or outside the grid)."""
        cells = self.containing_cell(xy)
        rows, cols = self.shape
        inside = (
            (cells[..., 0] >= 0)
            & (cells[..., 0] < rows)
            & (cells[..., 1] >= 0)
            & (cells[..., 1] < cols)
        )
        out = np.ones(cells.shape[:-1], dtype=bool)
        r, c = cells[inside][:, 0], cells[inside][:, 1]
        out[inside] = self.walls[r, c]
        return out

    @property
    def eval_goal(self) -> np.ndarray:
        """The fixed evaluation goal (x, y): the nominal point of the D4RL goal cell."""
        return self.nominal_point(self.goal_cell)

    def gym_map(self) -> list[list]:
        """The layout as gymnasium-robotics' ``maze_map`` (1 = wall, 0 = free)."""
        return [[1 if ch == "#" else 0 for ch in row] for row in self.layout]


MAZES: dict[str, MazeSpec] = {
    "umaze": MazeSpec(
        "umaze",
        "PointMaze_UMaze-v3",
        ("#####", "#GOO#", "###O#", "#OOO#", "#####"),
        (1, 1),
        300,
        1_000_000,
    ),
    "medium": MazeSpec(
        "medium",
        "PointMaze_Medium-v3",
        (
            "########",
            "#OO##OO#",
            "#OO#OOO#",
            "##OOO###",
            "#OO#OOO#",
            "#O#OO#O#",
            "#OOO#OG#",
            "########",
        ),
        (6, 6),
        600,
        2_000_000,
    ),
    "large": MazeSpec(
        "large",
        "PointMaze_Large-v3",
        (
            "############",
            "#OOOO#OOOOO#",
            "#O##O#O#O#O#",
            "#OOOOOO#OOO#",
            "#O####O###O#",
            "#OO#O#OOOOO#",
            "##O#O#O#O###",
            "#OO#OOO#OGO#",
            "############",
        ),
        (7, 9),
        800,
        4_000_000,
    ),
}


def maze_spec(maze: str) -> MazeSpec:
    """The :class:`MazeSpec` named ``maze`` (``umaze``, ``medium``, ``large``)."""
    if maze not in MAZES:
        raise ValueError(f"unknown maze {maze!r}; expected one of {sorted(MAZES)}")
    return MAZES[maze]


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


def _make_point_maze(spec: MazeSpec, **kwargs) -> gym.Env:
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
        super().__init__(_make_point_maze(spec, render_mode=render_mode))
        self.spec_maze = spec
        self.multi_goal = multi_goal
        self.reward_type = reward_type
        self.goal_radius = goal_radius
        self.goal = spec.eval_goal.copy()

    @property
    def point_env(self):
        return self.env.unwrapped.point_env

    def _sample_cell_point(self, rng: np.random.Generator) -> np.ndarray:
        cell = self.spec_maze.free_cells[rng.integers(len(self.spec_maze.free_cells))]
        return self.spec_maze.nominal_point(cell) + rng.uniform(-0.1, 0.1, size=2)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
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
    (the goal, also in Multi2D), ``("next", "success")``, ``step_count`` and
    ``episode_reward``; float32 throughout.

    Examples:
        >>> env = make_maze2d_env("umaze", seed=0)
        >>> td = env.rollout(5)
        >>> td["observation"].shape, td["next", "success"].dtype
        (torch.Size([5, 4]), torch.bool)
        >>> env.close()
    """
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
    base.set_info_dict_reader(default_info_dict_reader(["success"]))
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter(), InitTracker(), RewardSum()))
    if seed is not None:
        env.set_seed(seed)
    return env
