"""Tensor-only networks: the temporal U-Net, the return predictor, the dynamics VAEs."""

from torchrl_dadp.modules.models.dynamics_vae import (
    DynamicsVAE,
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
)
from torchrl_dadp.modules.models.temporal_unet import ReturnPredictor, TemporalUnet

__all__ = [
    "DynamicsVAE",
    "ForwardDynamicsVAE",
    "InverseDynamicsVAE",
    "ReturnPredictor",
    "TemporalUnet",
]
