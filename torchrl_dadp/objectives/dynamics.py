"""The dynamics VAE loss: negative ELBO (Eq. 10) plus the mean-prediction MSE (Eq. 13)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import dispatch
from tensordict.utils import NestedKey

from torchrl_dadp.modules.models.dynamics_vae import DynamicsVAE
from torchrl_dadp.normalization import as_normalization
from torchrl_dadp.objectives.common import KeyedLossModule, reduce_loss

__all__ = ["DynamicsVAELoss", "dynamics_test_mse"]


class DynamicsVAELoss(KeyedLossModule):
    """Train M_f or M_i: ``−ELBO + mse_weight · ‖M(x) − y‖²``.

    ``−ELBO = E_{q(z|x)}[−log p(y|z)] + kl_weight · KL(q(z|x) ‖ N(0, I))``
    (Eq. 10; one reparameterized sample; ``kl_weight = 1`` is the ELBO), and
    the MSE of the mean predictor (Eq. 13) trains the guidance signal itself.
    Works on transitions ``[B]`` or windows ``[B, H]`` (then
    ``("next", "observation")`` pairs with ``observation`` step by step, and the
    validity mask drops padded steps).

    Args:
        vae (DynamicsVAE): a :class:`~torchrl_dadp.modules.ForwardDynamicsVAE`
            or :class:`~torchrl_dadp.modules.InverseDynamicsVAE`.

    Keyword Args:
        kl_weight (float): Defaults to ``1.0``.
        mse_weight (float): Defaults to ``1.0``.
        reduction (str): Defaults to ``"mean"``.

    Examples:
        >>> from torchrl_dadp.modules import ForwardDynamicsVAE
        >>> loss = DynamicsVAELoss(ForwardDynamicsVAE(4, 2))
        >>> batch = TensorDict({"observation": torch.randn(8, 4), "action": torch.randn(8, 2),
        ...                     ("next", "observation"): torch.randn(8, 4)}, [8])
        >>> sorted(k for k in loss(batch).keys() if k.startswith("loss_"))
        ['loss_kl', 'loss_mse', 'loss_reconstruction']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable input keys.

        Attributes:
            observation (NestedKey): ``s_t``. Defaults to ``"observation"``.
            action (NestedKey): ``a_t``. Defaults to ``"action"``.
            next_observation (NestedKey): ``s_{t+1}``. Defaults to ``("next", "observation")``.

        The step validity mask is TorchRL's ``loss.loss_mask_key``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"
        next_observation: NestedKey = ("next", "observation")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_reconstruction", "loss_kl", "loss_mse", "mse", "kl"]
    _in_key_fields = ("observation", "action", "next_observation")

    vae: DynamicsVAE
    vae_params: TensorDictParams
    target_vae_params: TensorDictParams

    def __init__(
        self,
        vae: DynamicsVAE,
        *,
        kl_weight: float = 1.0,
        mse_weight: float = 1.0,
        reduction: str = "mean",
    ):
        super().__init__()
        if kl_weight < 0 or mse_weight < 0:
            raise ValueError(
                f"kl_weight and mse_weight must be non-negative, got {kl_weight}, {mse_weight}"
            )
        reduce_loss(torch.zeros(1), reduction)
        self.convert_to_functional(vae, "vae")
        self.kl_weight = kl_weight
        self.mse_weight = mse_weight
        self.reduction = reduction

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs = self._get(tensordict, "observation")
        valid = self._input_mask(tensordict, obs.shape[:-1])
        obs, act, nxt = (
            self._masked_input(obs, valid),
            self._masked_input(self._get(tensordict, "action"), valid),
            self._masked_input(self._get(tensordict, "next_observation"), valid),
        )
        with self.vae_params.to_module(self.vae):
            x, y = self.vae.inputs_targets(obs, act, nxt)
            out = self.vae(x)
            nll = self.vae.gaussian_nll(y, out["y_mean"], out["y_log_std"])
            kl = self.vae.kl_to_prior(out["z_mean"], out["z_log_std"])
            mean_pred = self.vae.decode(out["z_mean"])[0]
        mse = ((mean_pred - y) ** 2).mean(-1)  # ‖M(x) − y‖² / dim: residual or not, the same error

        def reduce(
            v,
        ):  # TorchRL's masked reduction: masked steps selected out (shape kept for "none")
            return self._reduce_loss(v, tensordict)

        return TensorDict(
            {
                "loss_reconstruction": reduce(nll),
                "loss_kl": self.kl_weight * reduce(kl),
                "loss_mse": self.mse_weight * reduce(mse),
                "mse": reduce(mse).detach() if self.reduction != "none" else mse.detach(),
                "kl": reduce(kl).detach() if self.reduction != "none" else kl.detach(),
            },
            batch_size=[],
        )


@torch.no_grad()
def dynamics_test_mse(
    vae: DynamicsVAE,
    observation: torch.Tensor,
    action: torch.Tensor,
    next_observation: torch.Tensor,
    *,
    normalization=None,
) -> dict[str, float]:
    """Held-out MSE of the mean predictor, per element, in normalized and raw units (Table 4).

    Inputs are raw; the VAE works in the units of ``normalization`` (a
    :class:`~torchrl_dadp.normalization.Normalization`; ``None``: raw units). Also returns the
    baselines the predictor must beat: copying the state (forward) or predicting the mean
    action of the held-out set (inverse).
    """
    norm = as_normalization(normalization)
    device = next(vae.parameters()).device
    observation, action, next_observation = (
        x.to(device) for x in (observation, action, next_observation)
    )
    obs_n, act_n, nxt_n = (
        norm.normalize("observation", observation),
        norm.normalize("action", action),
        norm.normalize("observation", next_observation),
    )
    if vae.kind == "forward":
        pred_n = vae.predict(obs_n, act_n)
        target_n, target, pred = nxt_n, next_observation, norm.denormalize("observation", pred_n)
        base_n, base = obs_n, observation
        baseline = "copy the state"
    else:
        pred_n = vae.predict(obs_n, nxt_n)
        target_n, target, pred = act_n, action, norm.denormalize("action", pred_n)
        base_n = act_n.mean(0, keepdim=True).expand_as(act_n)
        base = action.mean(0, keepdim=True).expand_as(action)
        baseline = "mean action"
    return {
        "mse_normalized": float(((pred_n - target_n) ** 2).mean()),
        "mse_raw": float(((pred - target) ** 2).mean()),
        "baseline": baseline,
        "baseline_mse_normalized": float(((base_n - target_n) ** 2).mean()),
        "baseline_mse_raw": float(((base - target) ** 2).mean()),
    }
