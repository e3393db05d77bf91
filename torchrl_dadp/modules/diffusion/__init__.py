"""The diffusion process, its samplers and the trajectory diffusion model."""

from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion
from torchrl_dadp.modules.diffusion.process import (
    DDIMSampler,
    DDPMSampler,
    DiffusionProcess,
    ReverseStep,
    SampleOutput,
    Sampler,
    StepContext,
    extract,
    final_step_variance,
    sample_loop,
)
from torchrl_dadp.modules.diffusion.schedules import cosine_beta_schedule, linear_beta_schedule
from torchrl_dadp.modules.layout import Inpainting

__all__ = [
    "DDIMSampler",
    "DDPMSampler",
    "DiffusionProcess",
    "Inpainting",
    "ReverseStep",
    "SampleOutput",
    "Sampler",
    "StepContext",
    "TrajectoryDiffusion",
    "cosine_beta_schedule",
    "extract",
    "final_step_variance",
    "linear_beta_schedule",
    "sample_loop",
]
