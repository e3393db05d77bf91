"""What the package's loss modules share: lazy ``in_keys`` from ``tensor_keys`` and reductions."""

from __future__ import annotations

import torch
from torchrl.objectives import LossModule

__all__ = ["KeyedLossModule", "reduce_loss"]


def reduce_loss(per_sample: torch.Tensor, reduction: str) -> torch.Tensor:
    """``"mean"``, ``"sum"`` or ``"none"`` (per sample)."""
    if reduction == "mean":
        return per_sample.mean()
    if reduction == "sum":
        return per_sample.sum()
    if reduction == "none":
        return per_sample
    raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")


class KeyedLossModule(LossModule):
    """A :class:`~torchrl.objectives.LossModule` whose ``in_keys`` are the ``tensor_keys`` named in ``_in_key_fields``.

    ``set_keys`` refreshes them (there is no value estimator to forward keys to).
    """

    _in_key_fields: tuple[str, ...] = ()

    def __init__(self):
        self._in_keys = None
        super().__init__()

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._in_keys = [getattr(self.tensor_keys, name) for name in self._in_key_fields]
        return self._in_keys

    @in_keys.setter
    def in_keys(self, value):
        self._in_keys = value
