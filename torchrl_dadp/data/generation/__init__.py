"""Dataset generators: Maze2D with the D4RL recipe, MuJoCo locomotion with the D4RL protocol."""

from torchrl_dadp.data.generation.locomotion import (
    D4RL_MEDIUM_LEVEL,
    LEVELS,
    episode_returns,
    evaluate_checkpoints,
    load_actor_checkpoint,
    make_sac_actor,
    rollout_episodes,
    save_actor_checkpoint,
    select_checkpoints,
)

__all__ = [
    "D4RL_MEDIUM_LEVEL",
    "LEVELS",
    "episode_returns",
    "evaluate_checkpoints",
    "load_actor_checkpoint",
    "make_sac_actor",
    "rollout_episodes",
    "save_actor_checkpoint",
    "select_checkpoints",
]
