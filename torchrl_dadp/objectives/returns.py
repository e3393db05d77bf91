"""The return-predictor loss (paper App. C.2; Diffuser's ``ValueDiffusion``)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch
from tensordict.utils import NestedKey

from torchrl_dadp.modules.diffusion.process import DiffusionProcess
from torchrl_dadp.modules.layout import TransitionLayout
from torchrl_dadp.modules.models.temporal_unet import ReturnPredictor
from torchrl_dadp.objectives.common import KeyedLossModule, reduce_loss

__all__ = ["ReturnLoss"]


class ReturnLoss(KeyedLossModule):
    """MSE between J(τ^i, i) and the Gaussian-normalized discounted return of the window.

    The target is ``(R − target_loc) / target_scale`` with ``R`` the discounted
    return from the window start to its episode's end (``return_to_go`` at
    ``t = 0``, see :func:`~torchrl_dadp.data.discounted_returns`), and
    ``target_loc`` / ``target_scale`` the dataset's mean and std (App. C.2's
    GaussianNormalizer; :meth:`fit_target` computes them). The input is the
    noised window ``τ^i = q(τ^i | τ^0)`` with ``s_0`` inpainted, ``i`` uniform:
    J is trained on every noise level it will see during guided sampling. Windows whose first
    step is masked (TorchRL's ``loss_mask_key``, e.g. padding) carry no loss.

    Args:
        return_predictor (ReturnPredictor): J.
        process (DiffusionProcess): the diffusion model's process (its schedule).
        layout (TransitionLayout): the diffusion model's layout.

    Keyword Args:
        target_loc, target_scale (float): return normalization. Defaults to 0 and 1.
        reduction (str): Defaults to ``"mean"``.

    Examples:
        >>> from torchrl_dadp.modules import DiffusionProcess, ReturnPredictor, TransitionLayout
        >>> loss = ReturnLoss(ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4)), DiffusionProcess(num_steps=5),
        ...                   TransitionLayout(4, 2), target_loc=10.0, target_scale=2.0)
        >>> batch = TensorDict({"observation": torch.randn(3, 8, 4), "action": torch.randn(3, 8, 2),
        ...                     "return_to_go": torch.randn(3, 8, 1)}, [3, 8])
        >>> loss(batch)["loss_return"].shape
        torch.Size([])
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable input keys.

        Attributes:
            observation (NestedKey): Defaults to ``"observation"``.
            action (NestedKey): Defaults to ``"action"``.
            return_to_go (NestedKey): discounted return per step ``[B, H(, 1)]``; its
                ``t = 0`` entry is the target. Defaults to ``"return_to_go"``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        return_to_go: NestedKey = "return_to_go"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_return", "return_pred_mean", "return_target_mean"]
    _in_key_fields = ("observation", "action", "return_to_go")

    return_predictor: ReturnPredictor
    return_predictor_params: TensorDictParams
    target_return_predictor_params: TensorDictParams

    def __init__(
        self,
        return_predictor: ReturnPredictor,
        process: DiffusionProcess,
        layout: TransitionLayout,
        *,
        target_loc: float = 0.0,
        target_scale: float = 1.0,
        reduction: str = "mean",
    ):
        super().__init__()
        if not target_scale > 0:
            raise ValueError(f"target_scale must be positive, got {target_scale}")
        reduce_loss(torch.zeros(1), reduction)
        self.convert_to_functional(return_predictor, "return_predictor")
        self.process = process
        self.layout = layout
        self.register_buffer("target_loc", torch.tensor(float(target_loc)))
        self.register_buffer("target_scale", torch.tensor(float(target_scale)))
        self.reduction = reduction

    @staticmethod
    def fit_target(returns: torch.Tensor) -> tuple[float, float]:
        """Mean and std (population, clamped ≥ 1e-6) of the window-start returns."""
        returns = returns.reshape(-1).double()
        return float(returns.mean()), float(returns.std(correction=0).clamp_min(1e-6))

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs = self._get(tensordict, "observation")
        valid = self._input_mask(tensordict, obs.shape[:-1])
        obs = self._masked_input(obs, valid)
        x0 = self.layout.pack(obs, self._masked_input(self._get(tensordict, "action"), valid))
        rtg = self._get(tensordict, "return_to_go")
        returns = rtg[..., 0, 0] if rtg.ndim == x0.ndim else rtg[..., 0]
        if valid is not None:
            returns = torch.where(valid[..., 0], returns, torch.zeros_like(returns))
        target = (returns - self.target_loc) / self.target_scale
        conditioning = self.layout.inpainting(x0.shape[-2], observation=obs[..., 0, :])
        t = torch.randint(0, self.process.num_steps, x0.shape[:-2], device=x0.device)
        x_t = conditioning.apply(self.process.q_sample(x0, t, torch.randn_like(x0)))
        with self.return_predictor_params.to_module(self.return_predictor):
            pred = self.return_predictor(x_t, t)
        per_window = (pred - target) ** 2
        if valid is None:
            loss = reduce_loss(per_window, self.reduction)
        elif self.reduction == "none":
            loss = torch.where(valid[..., 0], per_window, torch.zeros_like(per_window))
        else:  # the window's target is its first step's return: valid windows only
            loss = self._reduce_loss(per_window, mask=valid[..., 0])
        return TensorDict(
            {
                "loss_return": loss,
                "return_pred_mean": pred.mean().detach(),
                "return_target_mean": target.mean().detach(),
            },
            batch_size=[],
        )
