"""One task description for every example: its evaluation env, episode length and score names.

A task is ``(kind, name)``: ``("maze2d", "umaze")`` (``multi_goal`` for Multi2D),
``("locomotion", "Hopper-v5")``, a user's own Gymnasium env ``("gym", "Pendulum-v1")``
or TorchRL env ``("custom", "package.module:make_env")``. The DADP example and the
baselines build their evaluation from these, so they run the same episodes and report the
same normalized score (the raw return for ``gym`` and ``custom``, which have no reference
scores).
"""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_dadp.envs.custom import gym_spec, load_env_factory, make_factory_env, make_gym_env
from torchrl_dadp.envs.locomotion import make_locomotion_env
from torchrl_dadp.envs.maze2d import make_maze2d_env, maze_spec

KINDS = ("maze2d", "locomotion", "gym", "custom")
FIELDS = (
    "kind",
    "name",
    "multi_goal",
    "level",
    "max_episode_steps",
    "observation_key",
    "goal_key",
)

__all__ = ["EvalTask", "UntrustedCodeError", "check_trusted", "module_imported_by"]


class UntrustedCodeError(ValueError):
    """A task read from a file (a bundle's card, a run folder's config, a results file) names a
    module that building it would import: refused unless the user trusts that file's code."""


def module_imported_by(kind: str, name: str) -> str | None:
    """The module that building the task ``(kind, name)`` imports by its name, or ``None``:
    ``custom`` imports its factory's module, and a Gymnasium id with a module prefix
    (``"module:Id"``, kinds ``gym`` and ``locomotion``) imports ``module`` first, as
    ``gymnasium.make`` does. A registered id, a maze or a locomotion name imports nothing new.

    Examples:
        >>> module_imported_by("custom", "my_envs.pendulum:make_env")
        'my_envs.pendulum'
        >>> module_imported_by("gym", "my_envs:Pendulum-v1"), module_imported_by("gym", "Pendulum-v1")
        ('my_envs', None)
    """
    name = str(name)
    if kind == "custom":
        module, sep, _ = name.partition(":")
        return module if sep else name.rpartition(".")[0] or name
    if kind in ("gym", "locomotion") and ":" in name:
        return name.partition(":")[0]
    return None


def check_trusted(kind, name, *, source, trust_code: bool) -> None:
    """Refuse a task read from ``source`` (a file) that would import a module named in it,
    unless ``trust_code``: one :class:`UntrustedCodeError` naming the file, the module and the
    opt-in. The user's own config and command line are trusted (no ``source``)."""
    module = module_imported_by(str(kind), name)
    if module is not None and source is not None and not trust_code:
        raise UntrustedCodeError(
            f"{source}: its task (kind {kind!r}, name {name!r}) would import the module "
            f"{module!r}; a file's task imports no code unless you trust the file: pass "
            "trust_code=True (command line: --trust-code)"
        )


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
    # gym / custom: the env's entries that hold the state and the goal (renamed to the
    # planner's "observation" and "desired_goal")
    observation_key: str = "observation"
    goal_key: str | None = None

    @classmethod
    def from_record(cls, record, *, source, trust_code: bool = False) -> EvalTask:
        """The task a file describes (``record``: :class:`EvalTask`'s fields, e.g. a bundle's
        ``card["task"]``), read from ``source`` (named in every error). A task that would import
        a module named in the file (:func:`module_imported_by`) is an
        :class:`UntrustedCodeError` unless ``trust_code``; an entry that is not a field fails
        naming it.

        Examples:
            >>> EvalTask.from_record({"kind": "maze2d", "name": "umaze"}, source="card.json").name
            'umaze'
            >>> EvalTask.from_record({"kind": "custom", "name": "m:f"}, source="b.pt")  # doctest: +ELLIPSIS
            Traceback (most recent call last):
            ...
            torchrl_dadp.envs.tasks.UntrustedCodeError: b.pt: its task (kind 'custom', name 'm:f') would import the module 'm'; ...
        """
        if not isinstance(record, dict) or not {"kind", "name"} <= set(record):
            raise ValueError(f"{source}: its task is not a dict with 'kind' and 'name': {record!r}")
        unknown = sorted(set(record) - set(FIELDS))
        if unknown:
            raise ValueError(f"{source}: its task has unknown entries {unknown}; expected {FIELDS}")
        check_trusted(record["kind"], record["name"], source=source, trust_code=trust_code)
        try:
            return cls(**record)
        except ValueError as err:
            raise ValueError(f"{source}: {err}") from None

    @classmethod
    def from_config(cls, cfg, *, source=None, trust_code: bool = False) -> EvalTask:
        """From an app config with ``env.{kind, name, multi_goal, max_episode_steps}`` (and
        ``env.{observation_key, goal_key}`` for ``gym`` / ``custom``) and ``data.level``; a bad
        entry fails naming its ``env.`` key. ``source``: the file the config was read from (a run
        folder's ``.hydra/config.yaml``, a ``results.json``): its task imports no module it
        names unless ``trust_code`` (:func:`check_trusted`); without ``source`` the config is
        the user's own (the apps' command line), trusted."""
        check_trusted(cfg.env.kind, cfg.env.name, source=source, trust_code=trust_code)
        try:
            return cls(
                cfg.env.kind,
                cfg.env.name,
                multi_goal=cfg.env.multi_goal,
                level=cfg.data.level,
                max_episode_steps=cfg.env.max_episode_steps,
                observation_key=cfg.env.get("observation_key") or "observation",
                goal_key=cfg.env.get("goal_key"),
            )
        except ValueError as err:
            message = str(err)
            raise ValueError(
                message if message.startswith("env.") else f"env.name={cfg.env.name!r}: {message}"
            ) from None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"env.kind={self.kind!r}: expected one of {list(KINDS)}")
        # an unknown maze or Gymnasium id, or a factory that does not import, fails here
        if self.kind == "maze2d":
            maze_spec(self.name)
        if self.kind == "gym":
            gym_spec(self.name)
        if self.kind == "custom":
            load_env_factory(self.name)
        if self.kind == "custom" and self.max_episode_steps is None:
            raise ValueError(
                f"env.max_episode_steps: an env of kind 'custom' ({self.name}) needs its "
                "evaluation episode length"
            )
        if self.kind not in ("gym", "custom"):
            if (self.observation_key, self.goal_key) != ("observation", None):
                raise ValueError(
                    f"env.observation_key / env.goal_key are for env.kind gym or custom; "
                    f"{self.kind!r} names its own"
                )

    @property
    def max_steps(self) -> int:
        """Evaluation episode length (D4RL's 300 / 600 / 800 for the mazes, 1000 for MuJoCo,
        the registered limit of a Gymnasium id)."""
        if self.max_episode_steps is not None:
            return int(self.max_episode_steps)
        if self.kind == "gym":
            limit = gym_spec(self.name).max_episode_steps
            if limit is None:
                raise ValueError(
                    f"env.max_episode_steps: {self.name!r} registers no episode limit; set one"
                )
            return int(limit)
        return maze_spec(self.name).horizon if self.kind == "maze2d" else 1000

    @property
    def score_name(self) -> str | None:
        """The name of the normalized score (our PointMaze references for the mazes, D4RL's for
        MuJoCo); ``None`` (the raw return) for ``gym`` and ``custom``."""
        if self.kind == "maze2d":
            return f"{'multi2d' if self.multi_goal else 'maze2d'}-{self.name}-pointmaze"
        return self.d4rl_score_name

    @property
    def d4rl_score_name(self) -> str | None:
        """The D4RL dataset whose constants give the "D4RL-constant" score (``None``: none)."""
        if self.kind == "maze2d":
            return f"maze2d-{self.name}-v1"
        if self.kind == "locomotion":
            return f"{self.name.split('-')[0].lower()}-{self.level}-v2"
        return None

    def make_env(self, seed: int | None = None):
        """The TorchRL evaluation env."""
        if self.kind == "maze2d":
            return make_maze2d_env(
                self.name,
                multi_goal=self.multi_goal,
                max_episode_steps=self.max_episode_steps,
                seed=seed,
            )
        if self.kind == "locomotion":
            return make_locomotion_env(self.name, seed=seed)
        keys = dict(observation_key=self.observation_key, goal_key=self.goal_key)
        if self.kind == "gym":
            return make_gym_env(self.name, seed=seed, max_episode_steps=self.max_steps, **keys)
        return make_factory_env(self.name, seed=seed, max_episode_steps=self.max_steps, **keys)
