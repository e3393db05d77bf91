"""Diffuser's EMA schedule as a TorchRL target-parameter updater."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import Tensor
from torchrl.objectives import SoftUpdate

__all__ = ["DiffuserEMA"]


class DiffuserEMA(SoftUpdate):
    """EMA of a loss module's parameters on Diffuser's schedule (``diffuser/utils/training.py``).

    :meth:`step` is called after every optimizer update (TorchRL's
    ``TargetNetUpdaterHook`` does it). Update ``k`` (counted from 0) acts only
    when ``k % update_every == 0``: before ``start_step`` it copies the model
    into the EMA weights (Diffuser's ``reset_parameters``), from then on it
    blends them, ``θ_ema ← eps · θ_ema + (1 − eps) · θ``
    (``update_model_average`` with ``beta = 0.995``). ``update_every=1,
    start_step=0`` is TorchRL's plain :class:`~torchrl.objectives.SoftUpdate`.

    The update counter is part of :meth:`state_dict`, so a resumed trainer keeps
    the schedule (:func:`~torchrl_dadp.trainers.make_offline_trainer` registers it).

    Args:
        loss_module: a loss with target parameters (e.g. :class:`~torchrl_dadp.objectives.DiffusionLoss`).

    Keyword Args:
        eps (float): EMA decay. Defaults to ``0.995`` (Diffuser's ``ema_decay``).
        update_every (int): updates between EMA steps. Defaults to ``10``.
        start_step (int): updates before which the EMA copies the model. Defaults to ``2000``.

    Examples:
        >>> import torch
        >>> from torchrl_dadp.modules import TemporalUnet, TrajectoryDiffusion, TransitionLayout
        >>> from torchrl_dadp.objectives import DiffusionLoss
        >>> loss = DiffusionLoss(TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)),
        ...                                          TransitionLayout(4, 2), num_steps=4))
        >>> ema = DiffuserEMA(loss, update_every=2, start_step=4)
        >>> [ema.step() for _ in range(6)] and ema.counter
        6
    """

    def __init__(
        self, loss_module, *, eps: float = 0.995, update_every: int = 10, start_step: int = 2000
    ):
        if not isinstance(update_every, int) or update_every < 1:
            raise ValueError(f"update_every must be an int >= 1, got {update_every!r}")
        if not isinstance(start_step, int) or start_step < 0:
            raise ValueError(f"start_step must be an int >= 0, got {start_step!r}")
        super().__init__(loss_module, eps=eps)
        self.update_every = update_every
        self.start_step = start_step
        self.counter = 0
        self._copy = False

    def step(self) -> None:
        """One call per update: every ``update_every`` calls the EMA weights move towards the
        online ones (before ``start_step`` they are copied)."""
        k, self.counter = self.counter, self.counter + 1
        if k % self.update_every:
            return
        self._copy = k < self.start_step
        super().step()

    def _step(self, p_source: Tensor, p_target: Tensor) -> None:
        if self._copy:
            p_target.data.copy_(p_source.data)
        else:
            super()._step(p_source, p_target)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "counter": self.counter}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        super().load_state_dict(state_dict)
        self.counter = int(state_dict.get("counter", self.counter))
