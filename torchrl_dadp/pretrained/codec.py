"""The bundles' weight codec: half precision, or 8 bits per output channel (``int8``)."""

from __future__ import annotations

from collections.abc import Mapping

import torch

DTYPES = ("float16", "bfloat16", "float32")


def quantize_int8(tensor: torch.Tensor) -> dict:
    """Symmetric 8-bit quantization per output channel (dim 0): ``{"int8", "scale"}``, with
    ``|dequantize(q) − w| ≤ scale / 2`` element-wise."""
    flat = tensor.detach().float().reshape(tensor.shape[0], -1)
    scale = flat.abs().amax(dim=1, keepdim=True).clamp_min(1e-12) / 127.0
    q = torch.round(flat / scale).clamp(-127, 127).to(torch.int8)
    return {"int8": q.reshape(tensor.shape), "scale": scale.reshape(-1, *[1] * (tensor.dim() - 1))}


def dequantize(entry) -> torch.Tensor:
    """The float32 tensor of a stored entry (a tensor of any float dtype, or :func:`quantize_int8`'s)."""
    if isinstance(entry, dict):
        return entry["int8"].float() * entry["scale"]
    return entry.float() if entry.is_floating_point() else entry


def _encode_state(state: Mapping[str, torch.Tensor], dtype: torch.dtype, int8: bool) -> dict:
    out = {}
    for key, value in state.items():
        value = value.detach().cpu()
        if not value.is_floating_point():
            out[key] = value
        elif int8 and value.dim() >= 2 and value.numel() >= 1024:
            out[key] = quantize_int8(value)
        else:
            out[key] = value.to(dtype)
    return out
