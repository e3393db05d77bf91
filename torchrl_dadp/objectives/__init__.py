"""Loss modules, one per trainable part: diffusion, return predictor, dynamics VAEs (and Diffuser's EMA)."""

from torchrl_dadp.objectives.common import KeyedLossModule, reduce_loss
from torchrl_dadp.objectives.diffusion import DiffusionLoss
from torchrl_dadp.objectives.dynamics import DynamicsVAELoss, dynamics_test_mse
from torchrl_dadp.objectives.ema import DiffuserEMA
from torchrl_dadp.objectives.guidance import DADPGuidanceLoss
from torchrl_dadp.objectives.returns import ReturnLoss

__all__ = [
    "DADPGuidanceLoss",
    "DiffuserEMA",
    "DiffusionLoss",
    "DynamicsVAELoss",
    "KeyedLossModule",
    "ReturnLoss",
    "dynamics_test_mse",
    "reduce_loss",
]
