"""D4RL's mazes, without a simulator: layouts, frames and the expert of the Maze2D data.

PointMaze v3 (gymnasium-robotics) uses D4RL's layouts in a centred frame: cell ``(row, col)``
has its centre at ``x = col + 0.5 − W/2``, ``y = H/2 − row − 0.5``. D4RL's mujoco-py model puts
its integer "cell" points 0.2 off the true cell centre towards +row/+col; :data:`D4RL_OFFSET`
keeps that nominal point, so targets, resets, waypoints and goals sit where D4RL's do relative
to the walls. :func:`d4rl_maze2d_to_pointmaze` converts D4RL's files into this frame.

:class:`QIterationPlanner` and :class:`WaypointController` are D4RL's Maze2D data policy (hard
Q-iteration on the grid, then a PD controller through noisy waypoints,
:mod:`torchrl_dadp.data.generation.maze2d`); the maze reference scores use the controller too.
Imported by :mod:`torchrl_dadp.envs` (the simulator) and :mod:`torchrl_dadp.data` (loading and
generating datasets) alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

__all__ = [
    "D4RL_OFFSET",
    "MAZES",
    "MazeSpec",
    "QIterationPlanner",
    "WaypointController",
    "d4rl_maze2d_to_pointmaze",
    "maze2d_frame_of",
    "maze_spec",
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
        """``(rows, columns)`` of the layout."""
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
        """The fixed evaluation goal ``(x, y)``, the nominal point of the D4RL goal cell."""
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


# NOOP, UP (-row), DOWN (+row), LEFT (-col), RIGHT (+col): D4RL gridcraft's order.
_MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])


class QIterationPlanner:
    """Grid paths by tabular hard Q-iteration (D4RL ``q_iteration``; 50 iterations, γ = 0.99)."""

    def __init__(
        self, spec: MazeSpec, *, iterations: int = 50, discount: float = 0.99, max_steps: int = 100
    ):
        self.spec = spec
        self.iterations = iterations
        self.discount = discount
        self.max_steps = max_steps
        walls = spec.walls
        rows, cols = walls.shape
        self._index = -np.ones(walls.shape, dtype=np.int64)
        free = spec.free_cells
        self._index[free[:, 0], free[:, 1]] = np.arange(len(free))
        # transition table [state, action] -> next state (blocked moves stay)
        nxt = np.zeros((len(free), len(_MOVES)), dtype=np.int64)
        for s, (r, c) in enumerate(free):
            for a, (dr, dc) in enumerate(_MOVES):
                rr, cc = r + dr, c + dc
                ok = 0 <= rr < rows and 0 <= cc < cols and not walls[rr, cc]
                nxt[s, a] = self._index[rr, cc] if ok else s
        self._next = nxt
        self._q_values = lru_cache(maxsize=None)(self._solve)
        self._paths: dict[tuple[int, int], list[tuple[int, int]]] = {}

    def _solve(self, target: int) -> np.ndarray:
        reward = np.zeros(len(self._next))
        reward[target] = 1.0
        value = np.zeros(len(self._next))
        for _ in range(self.iterations):
            q = reward[:, None] + self.discount * value[self._next]
            value = q.max(1)
        return q

    def path(self, start_cell, target_cell) -> list[tuple[int, int]]:
        """Cells visited after ``start_cell`` on the greedy path, ending at ``target_cell``."""
        s = int(self._index[tuple(start_cell)])
        g = int(self._index[tuple(target_cell)])
        if s < 0 or g < 0:
            raise ValueError(
                f"start {tuple(start_cell)} or target {tuple(target_cell)} is not a free cell"
            )
        key = (s, g)
        if key not in self._paths:
            q = self._q_values(g)
            cells = []
            for _ in range(self.max_steps):
                if s == g:
                    break
                s_next = int(self._next[s, int(np.argmax(q[s]))])
                if s_next != s:
                    cells.append(tuple(int(v) for v in self.spec.free_cells[s_next]))
                s = s_next
            self._paths[key] = cells
        return self._paths[key]


class WaypointController:
    """D4RL's ``WaypointController`` in PointMaze's frame (p = 10, d = −1, thresholds 0.1).

    Call it with the current position, velocity (qvel) and target; it returns
    ``(action, done)``. It replans whenever the target changes and remembers
    which waypoints it has passed (it is not Markovian).
    """

    def __init__(
        self,
        spec: MazeSpec,
        rng: np.random.Generator,
        *,
        p_gain: float = 10.0,
        d_gain: float = -1.0,
        solve_thresh: float = 0.1,
        vel_thresh: float = 0.1,
        jitter: float = 0.2,
    ):
        self.spec = spec
        self.rng = rng
        self.planner = QIterationPlanner(spec)
        self.p_gain, self.d_gain = p_gain, d_gain
        self.solve_thresh, self.vel_thresh = solve_thresh, vel_thresh
        self.jitter = jitter
        self._target = None
        self._prev = None

    def _plan(self, position: np.ndarray, target: np.ndarray) -> None:
        cells = self.planner.path(self.spec.nominal_cell(position), self.spec.nominal_cell(target))
        points = [self.spec.nominal_point(c) for c in cells[:-1]]
        # D4RL: cell - U(0,1)·0.2 per (row, col) axis; -row is +y, -col is -x here.
        waypoints = [
            p + self.rng.uniform(size=2) * self.jitter * np.array([-1.0, 1.0]) for p in points
        ]
        self._waypoints = waypoints + [np.array(target, dtype=np.float64)]
        self._index = 0
        self._target = np.array(target, dtype=np.float64)

    def __call__(self, position: np.ndarray, velocity: np.ndarray, target: np.ndarray):
        if self._target is None or np.any(self._target != target):
            self._plan(position, target)
        if self._prev is None:
            self._prev = position.copy()
        displacement = np.linalg.norm(self._prev - position)
        solved = (
            np.linalg.norm(position - self._target) < self.solve_thresh
            and displacement < self.vel_thresh
        )
        waypoint = self._target if solved else self._waypoints[self._index]
        action = self.p_gain * (waypoint - position) + self.d_gain * velocity
        if (
            not solved
            and np.linalg.norm(position - waypoint) < self.solve_thresh
            and displacement < self.vel_thresh
            and self._index < len(self._waypoints) - 1
        ):
            self._index += 1
        self._prev = position.copy()
        return np.clip(action, -1.0, 1.0), bool(solved)

    def reset(self) -> None:
        self._target = None
        self._prev = None
