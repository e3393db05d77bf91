"""The trajectory diffusion loss (paper Eq. 21; Diffuser's ``GaussianDiffusion.p_losses``)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch
from tensordict.utils import NestedKey

from torchrl_dadp.modules.diffusion.model import TrajectoryDiffusion
from torchrl_dadp.objectives.common import KeyedLossModule, reduce_loss

__all__ = ["DiffusionLoss"]


class DiffusionLoss(KeyedLossModule):
    """Denoising loss of a :class:`~torchrl_dadp.modules.TrajectoryDiffusion` on ``[batch, horizon]`` windows.

    ``L = E_{τ, ε, i} Σ_{t,d} w_{t,d} m_t (f_θ(τ^i, i) − y)² / (H·D)`` with
    ``y = ε`` (``prediction_type="epsilon"``, Eq. 21) or ``y = τ^0``
    (``"sample"``, Diffuser's locomotion setting); ``i`` uniform over the
    training steps. As in Diffuser, the conditioned entries (``s_0``, and
    ``s_{H-1}`` with ``condition_on_goal``) are inpainted into ``τ^i`` and
    carry no loss; the first action's entries weigh ``action_weight``
    (Diffuser: 10 locomotion, 1 Maze2D). ``m_t`` is the window validity mask,
    TorchRL's ``loss_mask_key`` (``("collector", "mask")`` from
    :class:`~torchrl_dadp.data.TrajectoryWindowSampler`; all ones when absent); masked steps are
    selected out, so a NaN there does not reach the loss.

    The model is registered with target parameters, so an EMA copy is kept
    by :class:`~torchrl.objectives.SoftUpdate` (``SoftUpdate(loss, eps=0.995)``,
    Diffuser's decay) and used at evaluation with
    ``with loss.target_diffusion_model_params.to_module(loss.diffusion_model): ...``.

    Args:
        diffusion_model (TrajectoryDiffusion): denoiser + process + layout.

    Keyword Args:
        action_weight (float): weight of ``a_0``. Defaults to ``10.0``.
        condition_on_goal (bool): also inpaint the last state (Maze2D). Defaults to ``False``.
        first_transition_weight (float): a factor on the entries of index 1 (s_1, a_1: the
            transition out of the inpainted s_0), an option beside Diffuser's uniform weights for
            plans that continue from where the agent is. Defaults to ``1.0`` (the paper's).
        last_transition_weight (float): the same on index H−2 (the transition into the inpainted
            goal). Defaults to ``1.0``.
        reduction (str): ``"mean"``, ``"sum"`` or ``"none"`` (per window). Defaults to ``"mean"``.

    Examples:
        >>> from torchrl_dadp.modules import TemporalUnet, TransitionLayout, TrajectoryDiffusion
        >>> model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=5)
        >>> loss = DiffusionLoss(model)
        >>> batch = TensorDict({"observation": torch.randn(3, 8, 4), "action": torch.randn(3, 8, 2)}, [3, 8])
        >>> out = loss(batch)
        >>> sorted(out.keys())
        ['a0_loss', 'loss_diffusion']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable input keys.

        Attributes:
            observation (NestedKey): window observations ``[B, H, obs_dim]``. Defaults to ``"observation"``.
            action (NestedKey): window actions ``[B, H, act_dim]``. Defaults to ``"action"``.

        The step validity mask is TorchRL's ``loss.loss_mask_key``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_diffusion", "a0_loss"]
    _in_key_fields = ("observation", "action")

    diffusion_model: TrajectoryDiffusion
    diffusion_model_params: TensorDictParams
    target_diffusion_model_params: TensorDictParams

    def __init__(
        self,
        diffusion_model: TrajectoryDiffusion,
        *,
        action_weight: float = 10.0,
        condition_on_goal: bool = False,
        first_transition_weight: float = 1.0,
        last_transition_weight: float = 1.0,
        reduction: str = "mean",
    ):
        super().__init__()
        for name, value in (
            ("action_weight", action_weight),
            ("first_transition_weight", first_transition_weight),
            ("last_transition_weight", last_transition_weight),
        ):
            if not value >= 0 or value == float("inf"):
                raise ValueError(f"{name} must be a finite non-negative number, got {value}")
        reduce_loss(torch.zeros(1), reduction)  # validates the name
        self.convert_to_functional(diffusion_model, "diffusion_model", create_target_params=True)
        self.layout = diffusion_model.layout
        self.action_weight = action_weight
        self.condition_on_goal = condition_on_goal
        self.first_transition_weight = float(first_transition_weight)
        self.last_transition_weight = float(last_transition_weight)
        self.reduction = reduction

    def ema_state_dict(self) -> dict[str, torch.Tensor]:
        """The EMA (target) weights as a ``state_dict`` of the diffusion model, for checkpoints."""
        with self.target_diffusion_model_params.to_module(self.diffusion_model):
            return {k: v.detach().clone() for k, v in self.diffusion_model.state_dict().items()}

    def loss_weights(self, horizon: int, device=None) -> torch.Tensor:
        """``w [H, D]``: 1, with ``action_weight`` on ``a_0``, the transition weights on indices 1
        and H−2, and 0 on conditioned entries.

        Examples:
            >>> from torchrl_dadp.modules import TemporalUnet, TransitionLayout, TrajectoryDiffusion
            >>> model = TrajectoryDiffusion(TemporalUnet(3, dim=8, dim_mults=(1, 2)), TransitionLayout(2, 1), num_steps=5)
            >>> w = DiffusionLoss(model, action_weight=1.0, first_transition_weight=4.0, last_transition_weight=2.0, condition_on_goal=True).loss_weights(4)
            >>> w.tolist()
            [[1.0, 0.0, 0.0], [4.0, 4.0, 4.0], [2.0, 2.0, 2.0], [1.0, 0.0, 0.0]]
        """
        w = torch.ones(horizon, self.layout.transition_dim, device=device)
        if horizon > 2:
            w[1] *= self.first_transition_weight
            w[horizon - 2] *= self.last_transition_weight
        w[0, self.layout.action_slice] = self.action_weight
        w[0, self.layout.observation_slice] = 0.0
        if self.condition_on_goal:
            w[horizon - 1, self.layout.observation_slice] = 0.0
        return w

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs = self._get(tensordict, "observation")
        act = self._get(tensordict, "action")
        valid = self._input_mask(tensordict, obs.shape[:-1])
        obs, act = self._masked_input(obs, valid), self._masked_input(act, valid)
        x0 = self.layout.pack(obs, act)
        horizon = x0.shape[-2]
        goal = obs[..., -1, :] if self.condition_on_goal else None
        conditioning = self.layout.inpainting(horizon, observation=obs[..., 0, :], goal=goal)

        with self.diffusion_model_params.to_module(self.diffusion_model):
            process = self.diffusion_model.process
            t = torch.randint(0, process.num_steps, x0.shape[:-2], device=x0.device)
            noise = torch.randn_like(x0)
            x_t = conditioning.apply(process.q_sample(x0, t, noise))
            prediction = self.diffusion_model(x_t, t)
            target = process.training_target(x0, noise)

        err = (prediction - target) ** 2
        if valid is not None:  # select, not multiply: a NaN on a padded step stays out
            err = torch.where(valid.unsqueeze(-1), err, torch.zeros_like(err))
        weights = self.loss_weights(horizon, x0.device)
        per_window = (err * weights).flatten(-2).sum(-1) / (horizon * self.layout.transition_dim)
        a0 = err[..., 0, self.layout.action_slice].mean(-1)
        return TensorDict(
            {
                "loss_diffusion": reduce_loss(per_window, self.reduction),
                "a0_loss": a0.mean().detach(),
            },
            batch_size=[],
        )
