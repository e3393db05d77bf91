"""The diffusion process, its samplers and the trajectory diffusion model."""

from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion
from torchrl_dadp.modules.diffusion.process import (
    DDIMSampler,
    DDPMSampler,
    DiffusionProcess,
    Inpainting,
    SampleOutput,
    extract,
    sample_loop,
)
from torchrl_dadp.modules.diffusion.schedules import cosine_beta_schedule, linear_beta_schedule

__all__ = [
    "DDIMSampler",
    "DDPMSampler",
    "DiffusionProcess",
    "Inpainting",
    "SampleOutput",
    "TrajectoryDiffusion",
    "cosine_beta_schedule",
    "extract",
    "linear_beta_schedule",
    "sample_loop",
]
