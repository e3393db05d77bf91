"""A trajectory diffusion model: denoiser network + diffusion process + transition layout."""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from torchrl_dadp.modules.diffusion.process import (
    DDIMSampler,
    DDPMSampler,
    DiffusionProcess,
    Inpainting,
    SampleOutput,
    sample_loop,
)
from torchrl_dadp.modules.layout import TransitionLayout

__all__ = ["TrajectoryDiffusion"]


class TrajectoryDiffusion(nn.Module):
    """Diffuser's ``GaussianDiffusion`` split cleanly: a denoiser, a :class:`DiffusionProcess`, a layout.

    Args:
        denoiser (nn.Module): ``(x [*B, H, D], t [*B]) -> [*B, H, D]``, e.g.
            :class:`~torchrl_dadp.modules.TemporalUnet`.
        layout (TransitionLayout): how observations and actions are packed.

    Keyword Args:
        num_steps, beta_schedule, prediction_type, clip_denoised: forwarded to
            :class:`DiffusionProcess` (training steps N; paper: 20 MuJoCo,
            256 Maze2D).
        start_relative (bool): plan states relative to s_0 (an option beside Diffuser's
            parameterization, ``prediction_type="sample"`` only): the network predicts every
            state's offset from the inpainted s_0 of its input, ``τ̂^0_s[j] = s_0 + f(τ^i, i)[j]``,
            so a plan that stays where the agent is is the untrained network's output and
            continuing from s_0 is what it learns first. Defaults to ``False`` (the paper's).

    Examples:
        >>> from torchrl_dadp.modules import TemporalUnet, TransitionLayout
        >>> layout = TransitionLayout(4, 2)
        >>> model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), layout, num_steps=5)
        >>> s0 = torch.zeros(3, 4)
        >>> out = model.sample(horizon=8, observation=s0)
        >>> out.trajectory.shape, bool((layout.unpack(out.trajectory)[0][:, 0] == 0).all())
        (torch.Size([3, 8, 6]), True)
    """

    def __init__(
        self,
        denoiser: nn.Module,
        layout: TransitionLayout,
        *,
        num_steps: int = 20,
        beta_schedule: str = "cosine",
        prediction_type: Literal["epsilon", "sample"] = "epsilon",
        clip_denoised: bool = False,
        start_relative: bool = False,
    ):
        super().__init__()
        if start_relative and prediction_type != "sample":
            raise ValueError(
                "start_relative=True needs prediction_type='sample' (offsets of the clean plan's "
                f"states from s_0), got {prediction_type!r}"
            )
        transition_dim = getattr(denoiser, "transition_dim", layout.transition_dim)
        if transition_dim != layout.transition_dim:
            raise ValueError(
                f"denoiser transition_dim {transition_dim} does not match the layout's {layout.transition_dim}"
            )
        self.denoiser = denoiser
        self.layout = layout
        self.hparams = {
            "num_steps": num_steps,
            "beta_schedule": beta_schedule,
            "prediction_type": prediction_type,
            "clip_denoised": clip_denoised,
            "layout": {
                "observation_dim": layout.observation_dim,
                "action_dim": layout.action_dim,
                "order": layout.order,
            },
        }
        self.start_relative = bool(start_relative)
        if self.start_relative:  # only when set: the paper's models keep their records
            self.hparams["start_relative"] = True
        self.process = DiffusionProcess(
            num_steps=num_steps,
            beta_schedule=beta_schedule,
            prediction_type=prediction_type,
            clip_denoised=clip_denoised,
        )

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The denoiser's output for noisy trajectories ``x`` at steps ``t`` (with
        ``start_relative``, the states' offsets from ``x``'s s_0 added back)."""
        out = self.denoiser(x, t)
        if self.start_relative:
            obs = self.layout.observation_slice
            start = torch.zeros_like(out)
            start[..., obs] = x[..., :1, obs]
            out = out + start
        return out

    def sampler(
        self,
        kind: Literal["ddpm", "ddim"] = "ddpm",
        *,
        num_steps: int | None = None,
        eta: float = 0.0,
    ):
        """A :class:`DDPMSampler` or :class:`DDIMSampler` for this model's process."""
        if kind == "ddpm":
            if num_steps not in (None, self.process.num_steps):
                raise ValueError(
                    f"DDPM samples with the {self.process.num_steps} training steps; use kind='ddim' for {num_steps}"
                )
            return DDPMSampler(self.process)
        if kind == "ddim":
            return DDIMSampler(self.process, num_steps=num_steps, eta=eta)
        raise ValueError(f"unknown sampler {kind!r}; expected 'ddpm' or 'ddim'")

    @torch.no_grad()
    def sample(
        self,
        *,
        horizon: int,
        observation: torch.Tensor | None = None,
        goal: torch.Tensor | None = None,
        goal_index: torch.Tensor | None = None,
        batch_shape: tuple[int, ...] | None = None,
        sampler: Literal["ddpm", "ddim"] = "ddpm",
        num_sample_steps: int | None = None,
        eta: float = 0.0,
        guide=None,
        pre_guide=None,
        generator: torch.Generator | None = None,
        return_chain: bool = False,
        init: torch.Tensor | None = None,
        start_step: int | None = None,
        x0_hook=None,
        refine=None,
    ) -> SampleOutput:
        """Sample normalized trajectories ``[*batch, horizon, transition_dim]``.

        ``observation`` (``[*batch, obs_dim]``) fixes s_0 and ``goal`` the last
        state (Eq. 20; from ``goal_index`` on, per row, when given:
        :meth:`~torchrl_dadp.modules.TransitionLayout.inpainting`); without either,
        ``batch_shape`` gives the batch.
        Guides run with gradients enabled locally. ``init`` / ``start_step``: warm
        start from a given trajectory; ``x0_hook`` / ``refine``: feasibility inside the loop
        and a final projection (see :func:`sample_loop`).
        """
        conditioning: Inpainting | None = None
        if observation is not None or goal is not None:
            conditioning = self.layout.inpainting(
                horizon, observation=observation, goal=goal, goal_index=goal_index
            )
            ref = observation if observation is not None else goal
            batch_shape = tuple(ref.shape[:-1])
        elif batch_shape is None:
            raise ValueError("sample needs an observation, a goal or a batch_shape")
        return sample_loop(
            self if self.start_relative else self.denoiser,
            self.sampler(sampler, num_steps=num_sample_steps, eta=eta),
            (*batch_shape, horizon, self.layout.transition_dim),
            conditioning=conditioning,
            guide=guide,
            pre_guide=pre_guide,
            generator=generator,
            device=self.process.betas.device,
            return_chain=return_chain,
            init=init,
            start_step=start_step,
            x0_hook=x0_hook,
            refine=refine,
        )
