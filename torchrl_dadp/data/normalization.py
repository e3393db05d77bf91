"""Per-field normalizers as TorchRL transforms (Diffuser's ``GaussianNormalizer`` / ``LimitsNormalizer``).

Both are :class:`~torchrl.envs.transforms.ObservationNorm` subclasses in
``standard_normal`` mode, ``x̂ = (x − loc) / scale``:

* :class:`GaussianNormalizer`: ``loc`` = mean, ``scale`` = standard deviation
  (z-score; Diffuser's locomotion choice).
* :class:`LimitsNormalizer`: ``loc`` = (max + min) / 2, ``scale`` = (max − min) / 2,
  mapping the fitted range to [-1, 1] (Diffuser's Maze2D choice). Its inverse
  clamps to [-1, 1] first, as Diffuser's ``unnormalize`` does.

Statistics are fitted on valid steps only (a mask excludes window padding),
live in buffers (``state_dict`` round trips, ``.to(device)``), and a
zero-variance dimension gets ``scale = eps`` instead of a division by zero.
The same statistics serve the replay buffer (forward on ``observation`` and
``("next", "observation")``) and the evaluation env (``to_transform`` with
env keys; ``in_keys_inv=["action"]`` un-normalizes the policy's action).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs.transforms import Compose, ObservationNorm

__all__ = ["GaussianNormalizer", "LimitsNormalizer", "fit_normalizers", "NORMALIZERS"]

_DEFAULT_EPS = 1e-6


def _valid_rows(data: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if data.ndim == 0:
        raise ValueError("cannot fit a normalizer on a 0-dim tensor")
    feature_shape = data.shape[-1:] if data.ndim > 1 else ()
    rows = data.reshape(-1, *feature_shape)
    if mask is not None:
        mask = mask.reshape(-1).to(torch.bool)
        if mask.numel() != rows.shape[0]:
            raise ValueError(
                f"mask has {mask.numel()} entries but the data has {rows.shape[0]} steps"
            )
        rows = rows[mask]
    if rows.shape[0] == 0:
        raise ValueError("cannot fit a normalizer: no valid steps")
    if not torch.isfinite(rows).all():
        raise ValueError("cannot fit a normalizer on NaN or Inf values")
    return rows.to(torch.float64)


class _FieldNormalizer(ObservationNorm):
    kind: str = ""

    def __init__(
        self,
        loc: torch.Tensor,
        scale: torch.Tensor,
        *,
        in_keys: Sequence[NestedKey] = ("observation",),
        out_keys: Sequence[NestedKey] | None = None,
        in_keys_inv: Sequence[NestedKey] | None = None,
        out_keys_inv: Sequence[NestedKey] | None = None,
        eps: float = _DEFAULT_EPS,
    ):
        loc = torch.as_tensor(loc, dtype=torch.float32)
        scale = torch.as_tensor(scale, dtype=torch.float32).clamp_min(eps)
        if loc.shape != scale.shape:
            raise ValueError(f"loc {list(loc.shape)} and scale {list(scale.shape)} differ in shape")
        super().__init__(
            loc=loc,
            scale=scale,
            in_keys=list(in_keys),
            out_keys=None if out_keys is None else list(out_keys),
            in_keys_inv=None if in_keys_inv is None else list(in_keys_inv),
            out_keys_inv=None if out_keys_inv is None else list(out_keys_inv),
            standard_normal=True,
            eps=eps,
        )

    @classmethod
    def fit(
        cls,
        data: torch.Tensor,
        *,
        mask: torch.Tensor | None = None,
        in_keys: Sequence[NestedKey] = ("observation",),
        in_keys_inv: Sequence[NestedKey] | None = None,
        eps: float = _DEFAULT_EPS,
    ):
        """Fit on ``data`` (``[..., dim]``), using only the steps where ``mask`` is True.

        Subclasses define ``_stats(rows) -> (loc, scale)``.
        """
        loc, scale = cls._stats(_valid_rows(data, mask))
        return cls(loc, scale, in_keys=in_keys, in_keys_inv=in_keys_inv, eps=eps)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``(x − loc) / scale``; differentiable, on ``x``'s device."""
        return (x - self.loc.to(x.device)) / self.scale.to(x.device)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """``x · scale + loc``; differentiable, on ``x``'s device."""
        return x * self.scale.to(x.device) + self.loc.to(x.device)

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return self.normalize(obs)

    def _inv_apply_transform(self, state: torch.Tensor) -> torch.Tensor:
        return self.denormalize(state)

    def to_transform(
        self,
        *,
        in_keys: Sequence[NestedKey] = (),
        in_keys_inv: Sequence[NestedKey] = (),
    ):
        """A new transform with these statistics and other keys (e.g. for an env)."""
        return type(self)(
            self.loc.detach().clone(),
            self.scale.detach().clone(),
            in_keys=in_keys,
            in_keys_inv=in_keys_inv,
            eps=self.eps,
        )


class GaussianNormalizer(_FieldNormalizer):
    """Z-score normalization, ``(x − mean) / std``.

    Examples:
        >>> x = torch.tensor([[0.0, 10.0], [2.0, 10.0], [4.0, 10.0]])
        >>> norm = GaussianNormalizer.fit(x)
        >>> norm.normalize(x)[:, 0]
        tensor([-1.2247,  0.0000,  1.2247])
        >>> torch.allclose(norm.denormalize(norm.normalize(x)), x)
        True
    """

    kind = "gaussian"

    @classmethod
    def _stats(cls, rows):
        # Population std (Diffuser's np.std).
        return rows.mean(0), rows.std(0, correction=0)


class LimitsNormalizer(_FieldNormalizer):
    """Range normalization to ``[-1, 1]``: ``(x − (max+min)/2) / ((max−min)/2)``.

    :meth:`denormalize` clamps its input to ``[-1, 1]`` first (Diffuser's
    ``LimitsNormalizer.unnormalize``) unless ``clip=False``.

    Examples:
        >>> x = torch.tensor([[0.0], [1.0], [4.0]])
        >>> norm = LimitsNormalizer.fit(x)
        >>> norm.normalize(x).squeeze(-1)
        tensor([-1.0000, -0.5000,  1.0000])
        >>> norm.denormalize(torch.tensor([[3.0]]))
        tensor([[4.]])
    """

    kind = "limits"

    def __init__(self, loc, scale, *, clip: bool = True, **kwargs):
        super().__init__(loc, scale, **kwargs)
        self.clip = clip

    @classmethod
    def _stats(cls, rows):
        low, high = rows.min(0).values, rows.max(0).values
        return (high + low) / 2, (high - low) / 2

    def denormalize(self, x):
        if self.clip:
            x = x.clamp(-1.0, 1.0)
        return super().denormalize(x)

    def to_transform(self, *, in_keys=(), in_keys_inv=()):
        out = super().to_transform(in_keys=in_keys, in_keys_inv=in_keys_inv)
        out.clip = self.clip
        return out


NORMALIZERS: dict[str, type[_FieldNormalizer]] = {
    "gaussian": GaussianNormalizer,
    "limits": LimitsNormalizer,
}


def fit_normalizers(
    data: TensorDictBase,
    fields: Mapping[str, str],
    *,
    mask: torch.Tensor | NestedKey | None = None,
    eps: float = _DEFAULT_EPS,
) -> Compose:
    """Fit one normalizer per field of a transition or window TensorDict.

    Each normalizer transforms ``field`` and, where present,
    ``("next", field)``, so a fitted ``Compose`` can be appended to a replay
    buffer as it is (``buffer.append_transform(norms)``).

    Args:
        data (TensorDictBase): transitions ``[N]`` or windows ``[B, horizon]``.
        fields: field name → ``"gaussian"`` or ``"limits"``, e.g.
            ``{"observation": "gaussian", "action": "gaussian"}``.

    Keyword Args:
        mask: a boolean tensor or the key of one in ``data`` (e.g.
            ``("collector", "mask")``) selecting the valid steps.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.arange(6.0).reshape(3, 2),
        ...                  "action": torch.tensor([[-2.0], [0.0], [2.0]])}, [3])
        >>> norms = fit_normalizers(td, {"observation": "limits", "action": "gaussian"})
        >>> norms(td.clone())["observation"][:, 0]
        tensor([-1.,  0.,  1.])
    """
    if mask is not None and not isinstance(mask, torch.Tensor):
        mask = data.get(mask)
    transforms = []
    for field, kind in fields.items():
        if kind not in NORMALIZERS:
            raise ValueError(
                f"unknown normalizer {kind!r} for field {field!r}; expected one of {sorted(NORMALIZERS)}"
            )
        if field not in data.keys():
            raise KeyError(f"cannot fit a normalizer: no key {field!r} in the data")
        keys: list[NestedKey] = [field]
        if ("next", field) in data.keys(include_nested=True):
            keys.append(("next", field))
        transforms.append(NORMALIZERS[kind].fit(data.get(field), mask=mask, in_keys=keys, eps=eps))
    return Compose(*transforms)
