"""Modules: tensor-only networks, the diffusion process, world models and TensorDict wrappers."""

from torchrl_dadp.modules.action_rules import (
    ActionRule,
    FollowPath,
    InverseDynamicsActions,
    PlannedActions,
    TrackPlan,
    make_action_rule,
)
from torchrl_dadp.modules.diffusion import (
    DDIMSampler,
    DDPMSampler,
    DiffusionProcess,
    Inpainting,
    TrajectoryDiffusion,
    cosine_beta_schedule,
    sample_loop,
)
from torchrl_dadp.modules.feasibility import (
    ConsistencyProjection,
    ModelRollout,
    RolloutRanker,
    model_rollout,
)
from torchrl_dadp.modules.guidance import (
    VARIANTS,
    DADPGuide,
    DiffuserValueGuide,
    DynamicsEnergy,
    energy_curvature,
    make_guide,
    stable_max_variance,
)
from torchrl_dadp.modules.layout import TransitionLayout
from torchrl_dadp.modules.models import (
    DynamicsVAE,
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
)
from torchrl_dadp.modules.planner import DADPPlanner
from torchrl_dadp.modules.planner_spec import PlannerSpec
from torchrl_dadp.modules.proposal import PlanProposal
from torchrl_dadp.modules.world_model import (
    ForwardModelStep,
    GoalReward,
    ReturnAdvantage,
    VAEWorldModelEnv,
    make_vae_world_model,
)

__all__ = [
    "ActionRule",
    "ConsistencyProjection",
    "FollowPath",
    "InverseDynamicsActions",
    "ModelRollout",
    "PlannedActions",
    "RolloutRanker",
    "TrackPlan",
    "energy_curvature",
    "model_rollout",
    "stable_max_variance",
    "DADPPlanner",
    "PlanProposal",
    "PlannerSpec",
    "make_action_rule",
    "VARIANTS",
    "DiffuserValueGuide",
    "make_guide",
    "DADPGuide",
    "DynamicsEnergy",
    "DDIMSampler",
    "DDPMSampler",
    "DiffusionProcess",
    "DynamicsVAE",
    "ForwardDynamicsVAE",
    "ForwardModelStep",
    "GoalReward",
    "Inpainting",
    "InverseDynamicsVAE",
    "ReturnAdvantage",
    "ReturnPredictor",
    "TemporalUnet",
    "TrajectoryDiffusion",
    "TransitionLayout",
    "VAEWorldModelEnv",
    "cosine_beta_schedule",
    "make_vae_world_model",
    "sample_loop",
]
