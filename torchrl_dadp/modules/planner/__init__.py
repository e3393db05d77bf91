"""The DADP planner (Algorithm 1) in parts: the settings (:class:`PlannerSpec`), the planning call
(:class:`PlanProposal`), the action rules, the TorchRL policy that executes plans
(:class:`DADPPlanner`) and the factory that makes one from settings (:func:`make_planner`)."""

from torchrl_dadp.modules.planner.action_rules import (
    ACTION_MODES,
    ActionRule,
    FollowPath,
    InverseDynamicsActions,
    PlannedActions,
    TrackPlan,
    make_action_rule,
)
from torchrl_dadp.modules.planner.factory import make_planner
from torchrl_dadp.modules.planner.policy import DADPPlanner, check_env_sizes
from torchrl_dadp.modules.planner.proposal import PlanProposal
from torchrl_dadp.modules.planner.spec import PlannerSpec, parse_changes

__all__ = [
    "ACTION_MODES",
    "ActionRule",
    "DADPPlanner",
    "FollowPath",
    "InverseDynamicsActions",
    "PlanProposal",
    "PlannedActions",
    "PlannerSpec",
    "TrackPlan",
    "check_env_sizes",
    "make_action_rule",
    "make_planner",
    "parse_changes",
]
