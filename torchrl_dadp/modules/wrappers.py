"""TensorDict wrappers: key-aware views of the tensor-only modules (keys configurable, nothing else)."""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey

from torchrl_dadp.modules.models.dynamics_vae import DynamicsVAE

__all__ = ["dynamics_module", "trajectory_module"]


def dynamics_module(
    vae: DynamicsVAE,
    *,
    in_keys: Sequence[NestedKey] | None = None,
    out_key: NestedKey | None = None,
) -> TensorDictModule:
    """A ``TensorDictModule`` running the VAE's mean predictor ``predict``.

    Defaults: forward M_f reads ``observation``, ``action`` and writes
    ``("next", "observation_pred")``; inverse M_i reads ``observation``,
    ``("next", "observation")`` and writes ``action_pred``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_dadp.modules import ForwardDynamicsVAE
        >>> module = dynamics_module(ForwardDynamicsVAE(4, 2))
        >>> td = module(TensorDict({"observation": torch.zeros(3, 4), "action": torch.zeros(3, 2)}, [3]))
        >>> td["next", "observation_pred"].shape
        torch.Size([3, 4])
    """
    if vae.kind == "forward":
        in_keys = in_keys or ["observation", "action"]
        out_key = out_key or ("next", "observation_pred")
    elif vae.kind == "inverse":
        in_keys = in_keys or ["observation", ("next", "observation")]
        out_key = out_key or "action_pred"
    else:
        raise ValueError(f"expected a forward or inverse dynamics VAE, got kind {vae.kind!r}")
    return TensorDictModule(vae, in_keys=list(in_keys), out_keys=[out_key], method="predict")


def trajectory_module(
    diffusion_model,
    *,
    in_keys: Sequence[NestedKey] = ("trajectory", "diffusion_step"),
    out_key: NestedKey = "denoiser_output",
) -> TensorDictModule:
    """A ``TensorDictModule`` applying the denoiser to ``(trajectory [*B, H, D], diffusion_step [*B])``."""
    return TensorDictModule(diffusion_model, in_keys=list(in_keys), out_keys=[out_key])
