"""Evaluation environments: Maze2D / Multi2D on PointMaze v3, MuJoCo locomotion, a user's own
Gymnasium or TorchRL env."""

from torchrl_dadp.envs.custom import (
    gym_spec,
    load_env_factory,
    make_factory_env,
    make_gym_env,
    wrap_eval_env,
)
from torchrl_dadp.envs.evaluation import (
    evaluate_batched,
    evaluate_policy,
    evaluate_policy_sharded,
    plan_inconsistency,
    with_policy_state,
)
from torchrl_dadp.envs.locomotion import LOCOMOTION_ENVS, make_locomotion_env
from torchrl_dadp.envs.maze2d import (
    D4RL_OFFSET,
    MAZES,
    Maze2DTask,
    MazeSpec,
    d4rl_maze2d_to_pointmaze,
    make_maze2d_env,
    make_maze2d_gym,
    maze2d_frame_of,
    maze_spec,
)
from torchrl_dadp.envs.plan_check import (
    LocomotionSimulator,
    MazeSimulator,
    PlanRecorder,
    check_plans,
    make_simulator,
)
from torchrl_dadp.envs.planner_evaluation import evaluate_planner
from torchrl_dadp.envs.plots import plot_inconsistency, plot_maze_plans, plot_plan_check
from torchrl_dadp.envs.simulator import SIMULATOR, check_simulator, simulator_versions
from torchrl_dadp.envs.statistics import (
    bootstrap_interval,
    claim_verdict,
    mean_se,
    paired_difference,
    pool_moments,
    score_summary,
)
from torchrl_dadp.envs.tasks import (
    KINDS,
    EvalTask,
    UntrustedCodeError,
    check_trusted,
    module_imported_by,
)

__all__ = [
    "SIMULATOR",
    "check_simulator",
    "simulator_versions",
    "evaluate_planner",
    "claim_verdict",
    "mean_se",
    "EvalTask",
    "KINDS",
    "UntrustedCodeError",
    "check_trusted",
    "module_imported_by",
    "gym_spec",
    "load_env_factory",
    "make_factory_env",
    "make_gym_env",
    "wrap_eval_env",
    "d4rl_maze2d_to_pointmaze",
    "maze2d_frame_of",
    "bootstrap_interval",
    "evaluate_batched",
    "evaluate_policy",
    "with_policy_state",
    "evaluate_policy_sharded",
    "paired_difference",
    "pool_moments",
    "plan_inconsistency",
    "plot_inconsistency",
    "plot_maze_plans",
    "score_summary",
    "D4RL_OFFSET",
    "LOCOMOTION_ENVS",
    "MAZES",
    "Maze2DTask",
    "MazeSpec",
    "make_locomotion_env",
    "make_maze2d_env",
    "make_maze2d_gym",
    "maze_spec",
    "LocomotionSimulator",
    "MazeSimulator",
    "PlanRecorder",
    "check_plans",
    "make_simulator",
    "plot_plan_check",
]
