"""Optimizer steps: Adam as the paper sets it, one optimizer per network (:class:`PerNetworkStepper`)
and the accumulating stepper of :func:`~torchrl_dadp.trainers.make_offline_trainer`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.trainers import Trainer
from torchrl.trainers.trainers import MixedPrecisionOptimizationStepper, OptimizationStepper

__all__ = ["OptimizerGroup", "PerNetworkStepper", "make_adam"]


def make_adam(params, lr: float) -> torch.optim.Adam:
    """Adam with PyTorch's fused kernel wherever it runs (every parameter a float tensor on CPU or CUDA).

    The fused CPU kernel updates the 3.96M parameters of the paper's U-Net in
    about a quarter of the time of the default ``foreach`` implementation
    (``python benchmarks/bench_models.py`` prints both); the update rule is the same.

    Examples:
        >>> opt = make_adam(torch.nn.Linear(3, 2).parameters(), lr=1e-3)
        >>> opt.defaults["fused"]
        True
    """
    params = list(params)
    fused = bool(params) and all(
        p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in params
    )
    return torch.optim.Adam(params, lr=lr, fused=fused or None)


@dataclass
class OptimizerGroup:
    """One network's optimizer in a :class:`PerNetworkStepper`.

    Args:
        name: the group's name (``"actor"``, ``"qvalue"``, ...), used in checkpoints.
        loss_keys: the loss entries that train it (e.g. ``("loss_actor",)``).
        optimizer: its optimizer (e.g. ``make_adam(loss.actor_network_params.values(True, True), 3e-4)``).
        every: it steps every ``every`` updates (TD3's delayed actor: 2), counted from update 0.
    """

    name: str
    loss_keys: Sequence[str]
    optimizer: torch.optim.Optimizer
    every: int = 1


class PerNetworkStepper(OptimizationStepper):
    """One optimizer per network, each on its own loss entries and schedule (TorchRL's sota scripts).

    TorchRL's IQL / CQL / TD3+BC sota-implementations keep an Adam per network (actor, critic,
    value) with its own learning rate, and TD3+BC updates the actor and the target networks only
    every ``policy_update_delay`` critic updates. Each update here backpropagates the sum of the
    due groups' loss entries (TorchRL's losses detach the other networks, so each entry reaches
    only its own network), steps those groups' optimizers, and steps ``target_updater`` when
    update ``k`` satisfies ``k % target_every == 0``. The optimizers' states and the update
    counter are checkpointed with the trainer.
    """

    def __init__(
        self,
        groups: Sequence[OptimizerGroup],
        *,
        target_updater=None,
        target_every: int = 1,
        clip_norm: float | None = None,
    ):
        names = [g.name for g in groups]
        if not groups or len(set(names)) != len(names):
            raise ValueError(f"expected optimizer groups with distinct names, got {names}")
        for g in groups:
            if not isinstance(g.every, int) or g.every < 1:
                raise ValueError(
                    f"optimizer group {g.name!r}: every must be an int >= 1, got {g.every!r}"
                )
        if not isinstance(target_every, int) or target_every < 1:
            raise ValueError(f"target_every must be an int >= 1, got {target_every!r}")
        self.groups = list(groups)
        self.target_updater = target_updater
        self.target_every = target_every
        self.clip_norm = clip_norm
        self.updates = 0

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        k, self.updates = self.updates, self.updates + 1
        losses = trainer.compute_loss(sub_batch)
        due = [g for g in self.groups if k % g.every == 0]
        missing = [key for g in due for key in g.loss_keys if key not in losses.keys()]
        if missing:
            raise KeyError(f"the loss returned no {missing} (it has {sorted(losses.keys())})")
        total = sum(losses.get(key) for g in due for key in g.loss_keys)
        total.backward()
        for g in due:
            if self.clip_norm is not None:
                params = [p for group in g.optimizer.param_groups for p in group["params"]]
                torch.nn.utils.clip_grad_norm_(params, self.clip_norm)
            g.optimizer.step()
        for g in self.groups:  # gradients of groups not due this update are dropped
            g.optimizer.zero_grad(set_to_none=True)
        if self.target_updater is not None and k % self.target_every == 0:
            self.target_updater.step()
        return losses.detach()

    def state_dict(self) -> dict[str, Any]:
        """Every optimizer's state (TorchRL's ``state_dict`` protocol)."""
        return {"updates": self.updates, **{g.name: g.optimizer.state_dict() for g in self.groups}}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore every optimizer's state of :meth:`state_dict`."""
        self.updates = int(state_dict.get("updates", 0))
        for g in self.groups:
            if g.name in state_dict:
                g.optimizer.load_state_dict(state_dict[g.name])


class _OfflineStepper(MixedPrecisionOptimizationStepper):
    """TorchRL's accumulating stepper, reporting the same metric keys at every micro-batch.

    The Trainer averages the metrics of the micro-batches of one update key by key; the
    parent reports ``grad_norm`` only at the micro-batch that steps Adam, so with
    accumulation it is left out (the Trainer would fail on the missing key)."""

    def step(self, trainer, sub_batch):
        metrics = super().step(trainer, sub_batch)
        if self.gradient_accumulation_steps > 1:
            metrics.pop("grad_norm", None)
        return metrics
