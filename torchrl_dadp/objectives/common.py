"""What the package's loss modules share: ``in_keys`` from ``tensor_keys``, and TorchRL's masking.

Masking is TorchRL's: :attr:`~torchrl.objectives.LossModule.loss_mask_key` (``"auto"`` by
default: ``("collector", "mask")``, which :class:`~torchrl_dadp.data.TrajectoryWindowSampler`
writes for padded windows, and ``"shifted_valid"``; a key; or ``None``) selects the valid
steps, and :meth:`~torchrl.objectives.LossModule._reduce_loss` reduces over them, selecting
rather than multiplying. Masked steps are also zeroed before they reach a network
(:meth:`KeyedLossModule._masked_input`): a convolution mixes neighbouring steps, and a NaN input
times a zero gradient is still a NaN weight gradient. So a NaN on a masked step never reaches the
loss or its gradient.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import LossModule

from torchrl_dadp._checks import MissingEntryError, entry_names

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
    """A :class:`~torchrl.objectives.LossModule` whose ``in_keys`` are the ``tensor_keys`` named in
    ``_in_key_fields`` (refreshed by ``set_keys`` through TorchRL's ``_set_in_keys`` hook)."""

    _in_key_fields: tuple[str, ...] = ()

    def __init__(self):
        self._in_keys = None
        super().__init__()

    def _set_in_keys(self) -> None:
        # the entries it reads: its tensor keys, then the step masks it honours when present
        keys = [getattr(self.tensor_keys, name) for name in self._in_key_fields]
        self._in_keys = keys + [k for k in self._loss_mask_keys() if k not in keys]

    def _get(self, tensordict: TensorDictBase, field: str) -> torch.Tensor:
        """The input entry of ``tensor_keys.<field>``, or a ``KeyError`` naming the key, the
        field and the keys the input has."""
        key = getattr(self.tensor_keys, field)
        value = tensordict.get(key, None)
        if value is None:
            raise MissingEntryError(
                f"{type(self).__name__}: the input has no {key!r} entry (its {field!r} key; the "
                f"input has {entry_names(tensordict)}); point the loss at another with "
                f"loss.set_keys({field}=...)"
            )
        return value

    @property
    def in_keys(self):
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, value):
        self._in_keys = value

    def _input_mask(self, tensordict: TensorDictBase, shape: torch.Size) -> torch.Tensor | None:
        """The valid steps of the input (``[*shape]``, bool): every ``loss_mask_key`` entry present,
        ANDed (trailing singleton dimensions dropped); ``None`` when there is none."""
        mask = None
        for key in self._loss_mask_keys():
            entry = tensordict.get(key, None)
            if entry is None:
                continue
            entry = entry.to(torch.bool)
            while entry.ndim > len(shape) and entry.shape[-1] == 1:
                entry = entry.squeeze(-1)
            if entry.shape != shape:
                raise ValueError(
                    f"{type(self).__name__}: the mask {key!r} has shape {list(entry.shape)}, expected "
                    f"{list(shape)} (one entry per step)"
                )
            mask = entry if mask is None else mask & entry
        return mask

    @staticmethod
    def _masked_input(x: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
        """``x [*steps, dim]`` with its masked steps zeroed (selected, so NaNs there vanish)."""
        if valid is None:
            return x
        return torch.where(valid.unsqueeze(-1), x, torch.zeros_like(x))
