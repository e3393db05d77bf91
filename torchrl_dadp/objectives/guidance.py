"""The DADP guidance loss: λJ − βE and its parts on a TensorDict of trajectories (Eqs. 16–18)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from tensordict.utils import NestedKey

from torchrl_dadp.modules.guidance import DADPGuide
from torchrl_dadp.modules.layout import TransitionLayout
from torchrl_dadp.objectives.common import KeyedLossModule

__all__ = ["DADPGuidanceLoss"]


class DADPGuidanceLoss(KeyedLossModule):
    """The guidance objective of a :class:`~torchrl_dadp.modules.DADPGuide` as a TorchRL loss.

    On normalized trajectories ``[B, H]`` (``observation``, ``action``), it
    returns ``loss_dynamics = β_F E^F + β_I E^I`` and ``loss_return = −λJ``
    (batch means; their sum is ``−(λJ − βE)``, so minimising it ascends the
    guidance objective), ``objective`` (λJ − βE), the unweighted ``energy_forward``
    / ``energy_inverse`` / ``return`` means, and the per-step inconsistencies
    ``energy_forward_per_step`` / ``energy_inverse_per_step`` ``[B, H − 1]``. The
    same object scores plans during planning and reports evaluation metrics.
    J is evaluated at diffusion step ``diffusion_step`` (0: clean plans).

    Examples:
        >>> from torchrl_dadp.modules import DynamicsEnergy, ForwardDynamicsVAE, TransitionLayout
        >>> layout = TransitionLayout(4, 2)
        >>> guide = DADPGuide(forward_energy=DynamicsEnergy(ForwardDynamicsVAE(4, 2), layout), beta_f=0.1)
        >>> loss = DADPGuidanceLoss(guide, layout)
        >>> td = TensorDict({"observation": torch.randn(3, 8, 4), "action": torch.randn(3, 8, 2)}, [3, 8])
        >>> out = loss(td)
        >>> out["loss_dynamics"].shape, out["energy_forward_per_step"].shape
        (torch.Size([]), torch.Size([3, 7]))
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable input keys.

        Attributes:
            observation (NestedKey): normalized plan observations ``[B, H, obs_dim]``. Defaults to ``"observation"``.
            action (NestedKey): normalized plan actions ``[B, H, act_dim]``. Defaults to ``"action"``.
        """

        observation: NestedKey = "observation"
        action: NestedKey = "action"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_dynamics", "loss_return", "objective"]
    _in_key_fields = ("observation", "action")

    def __init__(self, guide: DADPGuide, layout: TransitionLayout, *, diffusion_step: int = 0):
        super().__init__()
        self.guide = guide
        self.layout = layout
        self.diffusion_step = diffusion_step

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        x = self.layout.pack(
            tensordict.get(self.tensor_keys.observation), tensordict.get(self.tensor_keys.action)
        )
        g = self.guide
        t = torch.full(x.shape[:-2], self.diffusion_step + 1, dtype=torch.long, device=x.device)
        objective, parts = g.objective(x, t)
        loss_dynamics = torch.zeros((), device=x.device)
        if "energy_forward" in parts:
            loss_dynamics = loss_dynamics + g.beta_f * parts["energy_forward"].mean()
        if "energy_inverse" in parts:
            loss_dynamics = loss_dynamics + g.beta_i * parts["energy_inverse"].mean()
        out = {
            "loss_dynamics": loss_dynamics,
            "loss_return": -g.lam * parts["return"].mean()
            if "return" in parts
            else torch.zeros((), device=x.device),
            "objective": objective.mean().detach(),
        }
        for name, energy in (("forward", g.forward_energy), ("inverse", g.inverse_energy)):
            if energy is not None:
                per_step = energy.per_step(x).detach()
                out[f"energy_{name}_per_step"] = per_step
                out[f"energy_{name}"] = per_step.sum(-1).mean()
        if "return" in parts:
            out["return"] = parts["return"].mean().detach()
        return TensorDict(out, batch_size=[])
