"""A user's own environment as an evaluation env: any registered Gymnasium id
(:func:`make_gym_env`) or a TorchRL env from a factory named by its dotted path
(:func:`make_factory_env`), with its observation and goal entries renamed to the planner's
(``"observation"``, ``"desired_goal"``) and the transforms every evaluation needs
(:func:`wrap_eval_env`)."""

from __future__ import annotations

import importlib

OBSERVATION = "observation"
GOAL = "desired_goal"

__all__ = ["gym_spec", "load_env_factory", "make_factory_env", "make_gym_env", "wrap_eval_env"]


def gym_spec(env_id: str):
    """Gymnasium's registered spec of ``env_id`` (its episode limit, ...), or a ``ValueError``
    naming the id ("module:Id" imports ``module`` first, as ``gymnasium.make`` does).

    Examples:
        >>> gym_spec("Pendulum-v1").max_episode_steps
        200
    """
    import gymnasium

    module, sep, registered = env_id.partition(":")
    try:
        if sep:  # what gymnasium.make does with such an id (gymnasium.spec does not)
            importlib.import_module(module)
        return gymnasium.spec(registered if sep else env_id)
    except Exception as err:  # gymnasium raises several error types for unknown ids
        raise ValueError(f"not a registered Gymnasium id: {env_id!r} ({err})") from err


def load_env_factory(path: str):
    """The callable named by ``path``: ``"package.module:function"`` (or
    ``"package.module.function"``), imported on the way.

    Examples:
        >>> load_env_factory("torchrl_dadp.envs:make_maze2d_env").__name__
        'make_maze2d_env'
    """
    module, sep, attr = path.partition(":")
    if not sep:
        module, _, attr = path.rpartition(".")
    if not module or not attr:
        raise ValueError(f"env factory {path!r}: expected a dotted path 'package.module:function'")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"env factory {path!r}: cannot import it ({err})") from err
    if not callable(factory):
        raise ValueError(f"env factory {path!r}: {type(factory).__name__} is not callable")
    return factory


def wrap_eval_env(
    env,
    *,
    observation_key="observation",
    goal_key=None,
    max_episode_steps: int | None = None,
):
    """``env`` as the evaluation and the planner read it: ``observation_key`` (and ``goal_key``)
    renamed to ``"observation"`` (``"desired_goal"``), float32 observations, and TorchRL's
    ``StepCounter`` (stopping at ``max_episode_steps``), ``InitTracker`` and ``RewardSum`` where
    the env does not have their entries yet."""
    from torchrl.envs import (
        Compose,
        DoubleToFloat,
        InitTracker,
        RenameTransform,
        RewardSum,
        StepCounter,
        TransformedEnv,
    )

    spec = env.observation_spec
    renames = [(observation_key, OBSERVATION)]
    if goal_key is not None:
        renames.append((goal_key, GOAL))
    name = getattr(env, "env_name", None) or type(env).__name__
    for key, _ in renames:
        if key not in spec.keys(True, True):
            raise ValueError(
                f"env {name!r}: no observation entry {key!r}; it has "
                f"{sorted(map(str, spec.keys(True, True)))} (set env.observation_key / "
                "env.goal_key)"
            )
    renames = [(key, new) for key, new in renames if key != new]
    transforms = []
    if renames:
        keys, new = zip(*renames)
        transforms.append(RenameTransform(in_keys=list(keys), out_keys=list(new)))
    transforms.append(DoubleToFloat())
    if "step_count" not in spec.keys():
        transforms.append(StepCounter(max_steps=max_episode_steps))
    if "is_init" not in spec.keys():
        transforms.append(InitTracker())
    if "episode_reward" not in spec.keys():
        transforms.append(RewardSum())
    return TransformedEnv(env, Compose(*transforms), auto_unwrap=False)


def make_gym_env(
    env_id: str,
    *,
    seed: int | None = None,
    observation_key="observation",
    goal_key=None,
    max_episode_steps: int | None = None,
    device="cpu",
):
    """``GymEnv(env_id)`` (any registered Gymnasium id; ``"module:Id"`` imports ``module``
    first) through :func:`wrap_eval_env`.

    Examples:
        >>> env = make_gym_env("Pendulum-v1", seed=0, max_episode_steps=5)
        >>> rollout = env.rollout(10)
        >>> rollout["observation"].shape, rollout["next", "episode_reward"].shape
        (torch.Size([5, 3]), torch.Size([5, 1]))
    """
    from torchrl.envs import GymEnv

    try:
        base = GymEnv(env_id, device=device)
    except Exception as err:  # gymnasium raises several error types for unknown ids
        raise ValueError(f"Gymnasium env {env_id!r}: this process cannot make it ({err})") from err
    return _seeded(
        wrap_eval_env(
            base,
            observation_key=observation_key,
            goal_key=goal_key,
            max_episode_steps=max_episode_steps,
        ),
        seed,
    )


def _seeded(env, seed: int | None):
    if seed is not None:
        env.set_seed(seed)
    return env


def make_factory_env(
    path: str,
    *,
    seed: int | None = None,
    observation_key="observation",
    goal_key=None,
    max_episode_steps: int | None = None,
):
    """The TorchRL env that the factory ``path`` (:func:`load_env_factory`) returns when called
    without arguments, through :func:`wrap_eval_env`."""
    from torchrl.envs import EnvBase

    env = load_env_factory(path)()
    if not isinstance(env, EnvBase):
        raise ValueError(
            f"env factory {path!r} returned a {type(env).__name__}; expected a TorchRL env "
            "(torchrl.envs.EnvBase: wrap a Gymnasium env in GymWrapper)"
        )
    keys = dict(observation_key=observation_key, goal_key=goal_key)
    return _seeded(wrap_eval_env(env, max_episode_steps=max_episode_steps, **keys), seed)
