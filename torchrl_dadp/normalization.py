"""The normalization boundary: raw units on one side, the models' units on the other.

:class:`Normalization` is the one object every part of the package normalizes through: the
training batches (applied as a TorchRL transform on its own keys, by
:class:`~torchrl_dadp.trainers.WindowBatchHook` or a replay buffer's ``append_transform``), the
planner's states, goals and plans, the inverse-dynamics action rule, the VAE world model, the
dynamics metrics (Table 4) and the simulator check of plans. It holds one field normalizer per
field (``"observation"``, ``"action"``); a field it lacks passes unchanged.

The field normalizers (Diffuser's ``GaussianNormalizer`` / ``LimitsNormalizer``) are
:class:`~torchrl.envs.transforms.ObservationNorm` subclasses in ``standard_normal`` mode,
``x̂ = (x − loc) / scale``:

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
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs.transforms import Compose, ObservationNorm

__all__ = [
    "GaussianNormalizer",
    "LimitsNormalizer",
    "NORMALIZERS",
    "Normalization",
    "as_normalization",
    "fit_normalizers",
]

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
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        in_keys_inv: Sequence[NestedKey] | None = None,
        out_keys_inv: Sequence[NestedKey] | None = None,
        eps: float = _DEFAULT_EPS,
    ):
        # without in_keys it transforms "observation" (ObservationNorm's default), and a
        # Normalization gives it the keys of the field it holds it for (_default_keys)
        self.keys_given = in_keys is not None
        in_keys = ("observation",) if in_keys is None else in_keys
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
        in_keys: Sequence[NestedKey] | None = None,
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


def _default_keys(field: str) -> list[NestedKey]:
    """The keys a field's normalizer transforms when none were given: the observation and the
    next observation, or the field alone (an action has no next one)."""
    return [field, ("next", field)] if field == "observation" else [field]


def _key_list(keys) -> list:
    """Nested keys as plain lists (``torch.load(weights_only=True)`` reads them back)."""
    return [list(k) if isinstance(k, tuple) else k for k in keys]


def _key_tuple(keys) -> list[NestedKey]:
    return [tuple(k) if isinstance(k, list) else k for k in keys]


class Normalization(Compose):
    """The one normalization boundary: windows, plans and single steps, raw ↔ normalized.

    A TorchRL :class:`~torchrl.envs.transforms.Compose` of field normalizers keyed by field, so the
    same object

    * normalizes a TensorDict on each field normalizer's own ``in_keys`` (a training batch, or a
      replay buffer with ``append_transform``),
    * normalizes and de-normalizes tensors of one field (:meth:`normalize`,
      :meth:`denormalize`; differentiable, on the input's device), and
    * normalizes and de-normalizes packed plans ``[..., H, obs_dim + act_dim]``
      (:meth:`normalize_plans`, :meth:`denormalize_plans`).

    A field it does not hold is the identity: ``Normalization()`` is raw units throughout. A
    field normalizer built without ``in_keys`` is held with the keys of its field (the
    observation and ``("next", "observation")``; the action alone), one that has ``in_keys`` with
    its own.

    Args:
        fields (dict, optional): field name → :class:`GaussianNormalizer` or
            :class:`LimitsNormalizer` (anything with ``normalize`` / ``denormalize``).

    Keyword Args:
        observation, action: the same, by name (``Normalization(observation=..., action=...)``).

    Examples:
        >>> from tensordict import TensorDict
        >>> obs = LimitsNormalizer(torch.tensor([1.0, 1.0]), torch.tensor([2.0, 2.0]),
        ...                        in_keys=["observation", ("next", "observation")])
        >>> norm = Normalization(observation=obs)
        >>> norm.normalize("observation", torch.tensor([[3.0, -1.0]]))
        tensor([[ 1., -1.]])
        >>> norm.normalize("action", torch.tensor([5.0]))  # no action normalizer: identity
        tensor([5.])
        >>> td = TensorDict({"observation": torch.tensor([[1.0, 3.0]]),
        ...                  "next": {"observation": torch.tensor([[3.0, 1.0]])}}, [1])
        >>> norm(td)["next", "observation"]
        tensor([[1., 0.]])
    """

    def __init__(self, fields: Mapping[str, Any] | None = None, **named: Any):
        fields = {**(fields or {}), **named}
        fields = {
            field: norm
            if getattr(norm, "keys_given", True)
            else norm.to_transform(in_keys=_default_keys(field), in_keys_inv=norm.in_keys_inv)
            for field, norm in fields.items()
            if norm is not None
        }
        super().__init__(*fields.values())
        self._field_names = tuple(fields)

    @classmethod
    def fit(cls, data: TensorDictBase, fields: Mapping[str, str], **kwargs) -> Normalization:
        """:func:`fit_normalizers`."""
        return fit_normalizers(data, fields, **kwargs)

    @property
    def fields(self) -> dict[str, _FieldNormalizer]:
        """``{field: normalizer}``, in construction order."""
        return dict(zip(self._field_names, self.transforms))

    def get(self, field: str, default=None):
        """The normalizer of ``field``, or ``default`` when it has none."""
        return self.fields.get(field, default)

    def __contains__(self, field) -> bool:
        return field in self._field_names

    def __getitem__(self, item):
        if isinstance(item, str):
            try:
                return self.fields[item]
            except KeyError:
                raise KeyError(
                    f"Normalization has no {item!r} normalizer (fields: {list(self._field_names)})"
                ) from None
        return super().__getitem__(item)

    def items(self):
        """``(field, normalizer)`` pairs, as a mapping's ``items``."""
        return self.fields.items()

    def normalize(self, field: str, x: torch.Tensor) -> torch.Tensor:
        """``x`` of ``field`` in the models' units (unchanged when the field has no normalizer)."""
        norm = self.get(field)
        return x if norm is None else norm.normalize(x)

    def denormalize(self, field: str, x: torch.Tensor) -> torch.Tensor:
        """``x`` of ``field`` back in raw units (unchanged when the field has no normalizer)."""
        norm = self.get(field)
        return x if norm is None else norm.denormalize(x)

    def normalize_plans(self, plans: torch.Tensor, layout) -> torch.Tensor:
        """Raw plans ``[..., H, D]`` (packed by ``layout``) in the models' units."""
        obs, act = layout.unpack(plans)
        return layout.pack(self.normalize("observation", obs), self.normalize("action", act))

    def denormalize_plans(self, plans: torch.Tensor, layout) -> torch.Tensor:
        """Normalized plans ``[..., H, D]`` back in raw units."""
        obs, act = layout.unpack(plans)
        return layout.pack(self.denormalize("observation", obs), self.denormalize("action", act))

    def tolerant(self) -> Normalization:
        """A copy (same statistics, same keys) that skips a key a TensorDict lacks, e.g.
        ``("next", "observation")`` of a plain window."""
        out = Normalization(
            {
                f: n.to_transform(in_keys=n.in_keys, in_keys_inv=n.in_keys_inv)
                for f, n in self.items()
            }
        )
        out.set_missing_tolerance(True)
        return out

    def state(self) -> dict:
        """``{field: {kind, loc, scale, in_keys}}`` on the CPU, for a checkpoint file."""
        return {
            field: {
                "kind": norm.kind,
                "loc": norm.loc.detach().cpu(),
                "scale": norm.scale.detach().cpu(),
                "in_keys": _key_list(norm.in_keys),
            }
            for field, norm in self.items()
        }

    @classmethod
    def from_state(cls, state: Mapping[str, Mapping[str, Any]]) -> Normalization:
        """The inverse of :meth:`state`. Files written before ``in_keys`` were recorded get
        ``[field, ("next", field)]`` for the observation and ``[field]`` otherwise."""
        fields = {}
        for field, entry in state.items():
            if entry.get("kind") not in NORMALIZERS:
                raise ValueError(
                    f"normalizer of {field!r}: unknown kind {entry.get('kind')!r}; expected one "
                    f"of {sorted(NORMALIZERS)}"
                )
            keys = entry.get("in_keys")
            if keys is None:
                keys = _default_keys(field)
            fields[field] = NORMALIZERS[entry["kind"]](
                entry["loc"], entry["scale"], in_keys=_key_tuple(keys)
            )
        return cls(fields)

    def __repr__(self) -> str:
        inner = ", ".join(f"{f}={type(n).__name__}" for f, n in self.items())
        return f"Normalization({inner})"


def as_normalization(value) -> Normalization:
    """``None`` → the identity, a ``{field: normalizer}`` mapping → a :class:`Normalization`, a
    :class:`Normalization` as it is."""
    if value is None:
        return Normalization()
    if isinstance(value, Normalization):
        return value
    if isinstance(value, Mapping):
        return Normalization(value)
    raise TypeError(
        f"expected a Normalization, a {{field: normalizer}} mapping or None, got {type(value).__name__}"
    )


def fit_normalizers(
    data: TensorDictBase,
    fields: Mapping[str, str],
    *,
    mask: torch.Tensor | NestedKey | None = None,
    eps: float = _DEFAULT_EPS,
) -> Normalization:
    """Fit one normalizer per field of a transition or window TensorDict: a :class:`Normalization`.

    Each normalizer transforms ``field`` and, where present, ``("next", field)``; the result is a
    TorchRL ``Compose``, so it can be appended to a replay buffer as it is
    (``buffer.append_transform(norms)``) or given to the trainer hook and the planner.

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
        >>> norms.normalize("action", torch.tensor([2.0]))
        tensor([1.2247])
    """
    if mask is not None and not isinstance(mask, torch.Tensor):
        mask = data.get(mask)
    out = {}
    for field, kind in fields.items():
        if kind not in NORMALIZERS:
            raise ValueError(
                f"unknown normalizer {kind!r} for field {field!r}; expected one of {sorted(NORMALIZERS)}"
            )
        if field not in data.keys():
            raise KeyError(
                f"cannot fit a normalizer: no key {field!r} in the data "
                f"(keys: {sorted(map(str, data.keys()))})"
            )
        keys: list[NestedKey] = [field]
        if ("next", field) in data.keys(include_nested=True):
            keys.append(("next", field))
        out[field] = NORMALIZERS[kind].fit(data.get(field), mask=mask, in_keys=keys, eps=eps)
    return Normalization(out)
