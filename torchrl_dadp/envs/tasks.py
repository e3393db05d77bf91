"""One task description for every example: its evaluation env, episode length and score names.

A task is ``(kind, name)``: ``("maze2d", "umaze")`` (``multi_goal`` for Multi2D)
or ``("locomotion", "Hopper-v5")``. The DADP example and the baselines build
their evaluation from these, so they run the same episodes and report the same
normalized score.
"""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_dadp.envs.locomotion import make_locomotion_env
from torchrl_dadp.envs.maze2d import make_maze2d_env, maze_spec

__all__ = ["EvalTask"]


@dataclass(frozen=True)
class EvalTask:
    """An evaluation task.

    Examples:
        >>> task = EvalTask("maze2d", "umaze")
        >>> task.score_name, task.d4rl_score_name, task.max_steps
        ('maze2d-umaze-pointmaze', 'maze2d-umaze-v1', 300)
        >>> EvalTask("locomotion", "Hopper-v5", level="medium").d4rl_score_name
        'hopper-medium-v2'
    """

    kind: str
    name: str
    multi_goal: bool = False
    level: str = "medium"
    max_episode_steps: int | None = None

    @classmethod
    def from_config(cls, cfg) -> EvalTask:
        """From an app config with ``env.{kind, name, multi_goal, max_episode_steps}`` and ``data.level``."""
        return cls(
            cfg.env.kind,
            cfg.env.name,
            multi_goal=cfg.env.multi_goal,
            level=cfg.data.level,
            max_episode_steps=cfg.env.max_episode_steps,
        )

    def __post_init__(self):
        if self.kind not in ("maze2d", "locomotion"):
            raise ValueError(f"task kind must be 'maze2d' or 'locomotion', got {self.kind!r}")
        if self.kind == "maze2d":
            maze_spec(self.name)  # unknown mazes fail here, naming the known ones

    @property
    def max_steps(self) -> int:
        """Evaluation episode length (D4RL's 300 / 600 / 800 for the mazes, 1000 for MuJoCo)."""
        if self.max_episode_steps is not None:
            return int(self.max_episode_steps)
        return maze_spec(self.name).horizon if self.kind == "maze2d" else 1000

    @property
    def score_name(self) -> str:
        """The normalized-score name: our PointMaze references for the mazes, D4RL's for MuJoCo."""
        if self.kind == "maze2d":
            return f"{'multi2d' if self.multi_goal else 'maze2d'}-{self.name}-pointmaze"
        return self.d4rl_score_name

    @property
    def d4rl_score_name(self) -> str:
        """The D4RL dataset whose constants give the "D4RL-constant" score."""
        if self.kind == "maze2d":
            return f"maze2d-{self.name}-v1"
        return f"{self.name.split('-')[0].lower()}-{self.level}-v2"

    def make_env(self, seed: int | None = None):
        """The TorchRL evaluation env."""
        if self.kind == "maze2d":
            return make_maze2d_env(
                self.name,
                multi_goal=self.multi_goal,
                max_episode_steps=self.max_episode_steps,
                seed=seed,
            )
        return make_locomotion_env(self.name, seed=seed)
