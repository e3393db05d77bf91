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
    """The guidance objective of a :class:`~torchrl_dadp.modules.DADPGuide` as a TorchRL loss (Eqs. 16–18).

    A real loss over *trajectories*: on normalized plans ``[B, H]`` (``observation``, ``action``)
    ``loss_dynamics + loss_return = −(λJ − β_F E^F − β_I E^I)`` (batch means), so minimising it
    with respect to the plans ascends the guidance objective (plan optimisation, or a consistency
    regulariser on sampled plans); gradients also reach the guide's networks when they require
    them. Metrics, detached: ``objective`` (λJ − βE), ``energy_forward`` / ``energy_inverse``
    (unweighted E per plan, batch mean) with ``energy_*_per_step`` ``[B, H − 1]``, and ``return``
    (J). Which entries exist depends on the guide (``out_keys`` lists them). Transitions touching
    a masked step (TorchRL's ``loss_mask_key``) are left out of every energy. J is evaluated at
    diffusion step ``diffusion_step`` (0: clean plans).

    Examples:
        >>> from torchrl_dadp.modules import DynamicsEnergy, ForwardDynamicsVAE, TransitionLayout
        >>> layout = TransitionLayout(4, 2)
        >>> guide = DADPGuide(forward_energy=DynamicsEnergy(ForwardDynamicsVAE(4, 2), layout), beta_forward=0.1)
        >>> loss = DADPGuidanceLoss(guide, layout)
        >>> loss.out_keys
        ['loss_dynamics', 'loss_return', 'objective', 'energy_forward', 'energy_forward_per_step']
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
    _in_key_fields = ("observation", "action")

    def __init__(self, guide: DADPGuide, layout: TransitionLayout, *, diffusion_step: int = 0):
        super().__init__()
        self.guide = guide
        self.layout = layout
        self.diffusion_step = diffusion_step
        keys = ["loss_dynamics", "loss_return", "objective"]
        for name, energy in (("forward", guide.forward_energy), ("inverse", guide.inverse_energy)):
            if energy is not None:
                keys += [f"energy_{name}", f"energy_{name}_per_step"]
        if guide.lam > 0:
            keys.append("return")
        self.out_keys = keys

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        obs = self._get(tensordict, "observation")
        valid = self._input_mask(tensordict, obs.shape[:-1])
        act = self._masked_input(self._get(tensordict, "action"), valid)
        x = self.layout.pack(self._masked_input(obs, valid), act)
        g = self.guide
        pair = None if valid is None else valid[..., :-1] & valid[..., 1:]  # both ends valid
        t = torch.full(x.shape[:-2], self.diffusion_step + 1, dtype=torch.long, device=x.device)
        objective, parts = g.objective(x, t, valid=pair, every_energy=True)  # Eq. 18
        zero = torch.zeros((), device=x.device)
        out = {"loss_dynamics": zero, "loss_return": zero}
        for name, beta in (("forward", g.beta_forward), ("inverse", g.beta_inverse)):
            if f"energy_{name}" in parts:
                out["loss_dynamics"] = out["loss_dynamics"] + beta * parts[f"energy_{name}"].mean()
                per_step = parts[f"energy_{name}_per_step"].detach()
                out[f"energy_{name}_per_step"] = per_step
                out[f"energy_{name}"] = per_step.sum(-1).mean()
        if "return" in parts:
            out["loss_return"] = -g.lam * parts["return"].mean()
            out["return"] = parts["return"].mean().detach()
        out["objective"] = objective.mean().detach()
        return TensorDict(out, batch_size=[])
