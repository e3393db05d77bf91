"""Diffuser's temporal U-Net and the return predictor J built on its encoder (paper App. B.1–B.2).

Reference: Janner et al. 2022, jannerm/diffuser ``diffuser/models/temporal.py``
(``TemporalUnet``, ``ValueFunction``). Same blocks and parameter count; the
differences are interface only: channel-last tensors ``[*batch, horizon,
transition_dim]`` with any number of batch dimensions, no unused ``cond``
argument, and a clear error for a horizon the down-sampling cannot halve.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

__all__ = [
    "Mish",
    "SinusoidalPosEmb",
    "Conv1dBlock",
    "ResidualTemporalBlock",
    "TemporalUnet",
    "ReturnPredictor",
]


# below this many elements ATen's mish kernel is faster than the one-exp form (measured on 2 CPU threads)
_MISH_FAST_NUMEL = 4096
_MISH_CLAMP = 15.0  # tanh(softplus(x)) == 1 in float32 well below this


def mish(x: torch.Tensor) -> torch.Tensor:
    """Mish, ``x · tanh(softplus(x))`` (Misra 2019), equal to :func:`torch.nn.functional.mish` to float32 rounding.

    Without autograd (sampling), from ``_MISH_FAST_NUMEL`` elements up, it is computed with one exp:
    with ``e = eˣ``, ``tanh(softplus(x)) = 1 − 2/(e² + 2e + 2)``, in place on one temporary, which
    is several times faster than ATen's CPU kernel (``python benchmarks/bench_models.py`` prints
    both). With autograd ATen's kernel is used: an autograd Function of the one-exp form (saving
    its intermediates) was tried and made J's gradient and the training step slower.

    Examples:
        >>> x = torch.linspace(-30, 30, 10001)
        >>> with torch.no_grad():
        ...     bool(torch.allclose(mish(x), torch.nn.functional.mish(x), atol=2e-6))
        True
    """
    if torch.is_grad_enabled() or x.numel() < _MISH_FAST_NUMEL or not x.dtype.is_floating_point:
        return nn.functional.mish(x)
    e = x.clamp(max=_MISH_CLAMP).exp_()
    return e.add(2).mul_(e).add_(2).reciprocal_().mul_(-2).add_(1).mul_(x)


class Mish(nn.Module):
    """:func:`mish` as a module (a drop-in for ``nn.Mish``; no parameters, so checkpoints are unchanged)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return mish(x)


class SinusoidalPosEmb(nn.Module):
    """Sinusoidal embedding of the diffusion step: ``[sin(k·ω_j) | cos(k·ω_j)]``, ``ω_j = 10000^{-j/(d/2-1)}``."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2 or dim < 4:
            raise ValueError(f"embedding dim must be even and >= 4, got {dim}")
        half = dim // 2
        freqs = torch.exp(torch.arange(half) * -(math.log(10000) / (half - 1)))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        arg = t.to(self.freqs.dtype).unsqueeze(-1) * self.freqs
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Conv1dBlock(nn.Sequential):
    """Conv1d → GroupNorm → Mish."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int = 8):
        super().__init__(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            Mish(),
        )


class ResidualTemporalBlock(nn.Module):
    """Two conv blocks; the projected step embedding is added after the first; 1×1 residual."""

    def __init__(self, in_channels: int, out_channels: int, embed_dim: int, kernel_size: int = 5):
        super().__init__()
        self.blocks = nn.ModuleList(
            [
                Conv1dBlock(in_channels, out_channels, kernel_size),
                Conv1dBlock(out_channels, out_channels, kernel_size),
            ]
        )
        self.time_mlp = nn.Sequential(Mish(), nn.Linear(embed_dim, out_channels))
        self.residual_conv = (
            nn.Conv1d(in_channels, out_channels, 1)
            if in_channels != out_channels
            else nn.Identity()
        )

    def forward(
        self, x: torch.Tensor, t: torch.Tensor, projection: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``x`` ``[B, C_in, H]``, ``t`` the step embedding ``[B, E]``; ``projection``
        (``[B or 1, C_out, 1]``), when given, replaces ``time_mlp(t)`` (a cached value of it)."""
        if projection is None:
            projection = self.time_mlp(t).unsqueeze(-1)
        out = self.blocks[0](x) + projection
        out = self.blocks[1](out)
        return out + self.residual_conv(x)


class _LayerNorm(nn.Module):
    """Channel LayerNorm of Diffuser's attention blocks (``[B, C, H]``)."""

    def __init__(self, dim: int, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.g = nn.Parameter(torch.ones(1, dim, 1))
        self.b = nn.Parameter(torch.zeros(1, dim, 1))

    def forward(self, x):
        var = torch.var(x, dim=1, unbiased=False, keepdim=True)
        mean = torch.mean(x, dim=1, keepdim=True)
        return (x - mean) / (var + self.eps).sqrt() * self.g + self.b


class _LinearAttention(nn.Module):
    """Residual pre-norm linear attention over the horizon (4 heads × 32), Diffuser's ``attention=True``."""

    def __init__(self, dim: int, heads: int = 4, dim_head: int = 32):
        super().__init__()
        self.scale = dim_head**-0.5
        self.heads = heads
        hidden = dim_head * heads
        self.norm = _LayerNorm(dim)
        self.to_qkv = nn.Conv1d(dim, hidden * 3, 1, bias=False)
        self.to_out = nn.Conv1d(hidden, dim, 1)

    def forward(self, x):
        b, _, n = x.shape
        q, k, v = self.to_qkv(self.norm(x)).chunk(3, dim=1)
        q, k, v = (u.reshape(b, self.heads, -1, n) for u in (q, k, v))
        q = q * self.scale
        k = k.softmax(dim=-1)
        context = torch.einsum("bhdn,bhen->bhde", k, v)
        out = torch.einsum("bhde,bhdn->bhen", context, q).reshape(b, -1, n)
        return x + self.to_out(out)


class _StepProjections:
    """Cache of every residual block's ``time_mlp(emb(i))`` per diffusion step ``i``, for sampling.

    A reverse chain calls the network N times with one step for the whole batch;
    the step embedding and the ~20 block projections (two dozen small ops, a
    tenth of a batch-1 forward) depend only on ``i`` and the weights. They are
    cached for CPU inputs with a uniform step when no gradient is recorded
    (``torch.no_grad`` / ``inference_mode``), and dropped whenever a parameter
    of the time path changes (tensor versions: optimizer steps, ``load_state_dict``).
    """

    def __init__(self, owner: nn.Module):
        self._blocks = [m for m in owner.modules() if isinstance(m, ResidualTemporalBlock)]
        self._params = list(owner.time_mlp.parameters()) + [
            p for b in self._blocks for p in b.time_mlp.parameters()
        ]
        self._key = None
        self._cache: dict[int, dict[nn.Module, torch.Tensor]] = {}

    def get(self, owner: nn.Module, t: torch.Tensor) -> dict[nn.Module, torch.Tensor]:
        """The cached projections of step ``t`` (flat int tensor), or ``{}`` when not cacheable."""
        if (
            torch.is_grad_enabled()
            or t.device.type != "cpu"
            or t.numel() == 0
            or torch.compiler.is_compiling()  # a compiled graph has its own constant folding
        ):
            return {}
        step = int(t[0])
        if t.numel() > 1 and not bool((t == step).all()):
            return {}
        key = tuple((p.dtype, p.data_ptr(), p._version) for p in self._params)
        if key != self._key:
            self._key, self._cache = key, {}
        if step not in self._cache:
            emb = owner.time_mlp(t[:1])
            self._cache[step] = {b: b.time_mlp(emb).unsqueeze(-1) for b in self._blocks}
        return self._cache[step]


def _time_mlp(dim: int) -> nn.Sequential:
    return nn.Sequential(
        SinusoidalPosEmb(dim), nn.Linear(dim, dim * 4), Mish(), nn.Linear(dim * 4, dim)
    )


def _flatten_batch(x: torch.Tensor, t: torch.Tensor, name: str, transition_dim: int):
    if x.ndim < 2 or x.shape[-1] != transition_dim:
        raise ValueError(
            f"{name} expects x of shape [*batch, horizon, {transition_dim}], got {list(x.shape)}"
        )
    batch = x.shape[:-2]
    t = torch.as_tensor(t, device=x.device)
    t = t.expand(batch) if t.shape != batch else t
    return x.reshape(-1, *x.shape[-2:]).transpose(1, 2), t.reshape(-1), batch


class TemporalUnet(nn.Module):
    """Diffuser's 1-D temporal U-Net denoiser (paper App. B.1).

    Channels ``transition_dim → dim·m`` for ``m`` in ``dim_mults``; two residual
    temporal blocks per level, stride-2 Conv1d down-sampling (not after the
    last level), two mid blocks, transposed-conv up-sampling with skip
    connections, a final conv block and a 1×1 projection.

    Args:
        transition_dim (int): features per time step (observation + action).

    Keyword Args:
        dim (int): base channels. Defaults to ``32``.
        dim_mults (tuple): channel multipliers per level. Defaults to ``(1, 2, 4, 8)``.
        kernel_size (int): temporal kernel. Defaults to ``5``.
        attention (bool): linear attention after each level. Defaults to ``False``.

    Shapes:
        ``forward(x, t)``: ``x`` ``[*batch, horizon, transition_dim]``, ``t``
        int ``[*batch]`` (or a scalar); output like ``x``. ``horizon`` must be a
        multiple of ``2 ** (len(dim_mults) - 1)``.

    Examples:
        >>> net = TemporalUnet(6, dim=8, dim_mults=(1, 2))
        >>> net(torch.randn(3, 16, 6), torch.tensor([0, 1, 2])).shape
        torch.Size([3, 16, 6])
        >>> sum(p.numel() for p in TemporalUnet(14).parameters())
        3956302
    """

    def __init__(
        self,
        transition_dim: int,
        *,
        dim: int = 32,
        dim_mults: Sequence[int] = (1, 2, 4, 8),
        kernel_size: int = 5,
        attention: bool = False,
    ):
        super().__init__()
        if transition_dim < 1:
            raise ValueError(f"transition_dim must be positive, got {transition_dim}")
        if dim % 8:
            raise ValueError(f"dim must be a multiple of 8 (GroupNorm(8)), got {dim}")
        self.transition_dim = transition_dim
        self.dim_mults = tuple(dim_mults)
        #: constructor arguments, for checkpoints
        self.hparams = {
            "transition_dim": transition_dim,
            "dim": dim,
            "dim_mults": list(self.dim_mults),
            "kernel_size": kernel_size,
            "attention": attention,
        }
        self.horizon_multiple = 2 ** (len(self.dim_mults) - 1)
        dims = [transition_dim, *(dim * m for m in self.dim_mults)]
        in_out = list(zip(dims[:-1], dims[1:]))
        self.time_mlp = _time_mlp(dim)

        def attn(channels):
            return _LinearAttention(channels) if attention else nn.Identity()

        self.downs = nn.ModuleList()
        for i, (d_in, d_out) in enumerate(in_out):
            last = i == len(in_out) - 1
            self.downs.append(
                nn.ModuleList(
                    [
                        ResidualTemporalBlock(d_in, d_out, dim, kernel_size),
                        ResidualTemporalBlock(d_out, d_out, dim, kernel_size),
                        attn(d_out),
                        nn.Conv1d(d_out, d_out, 3, 2, 1) if not last else nn.Identity(),
                    ]
                )
            )
        mid = dims[-1]
        self.mid_block1 = ResidualTemporalBlock(mid, mid, dim, kernel_size)
        self.mid_attn = attn(mid)
        self.mid_block2 = ResidualTemporalBlock(mid, mid, dim, kernel_size)
        self.ups = nn.ModuleList()
        for d_in, d_out in reversed(in_out[1:]):
            self.ups.append(
                nn.ModuleList(
                    [
                        ResidualTemporalBlock(d_out * 2, d_in, dim, kernel_size),
                        ResidualTemporalBlock(d_in, d_in, dim, kernel_size),
                        attn(d_in),
                        nn.ConvTranspose1d(d_in, d_in, 4, 2, 1),
                    ]
                )
            )
        self.final_conv = nn.Sequential(
            Conv1dBlock(dim, dim, kernel_size), nn.Conv1d(dim, transition_dim, 1)
        )
        self._projections = _StepProjections(self)

    def check_horizon(self, horizon: int) -> None:
        """Raise a ``ValueError`` unless the U-Net can halve ``horizon`` at every level."""
        if horizon % self.horizon_multiple:
            raise ValueError(
                f"horizon {horizon} is not divisible by 2 ** (len(dim_mults) - 1) = {self.horizon_multiple} "
                f"(dim_mults={self.dim_mults}); use a horizon that is a multiple of {self.horizon_multiple}"
            )

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        self.check_horizon(x.shape[-2])
        h, t, batch = _flatten_batch(x, t, "TemporalUnet", self.transition_dim)
        proj = self._projections.get(self, t)
        emb = None if proj else self.time_mlp(t)

        def res(block, h):
            return block(h, emb, proj.get(block))

        skips = []
        for block1, block2, attn, down in self.downs:
            h = attn(res(block2, res(block1, h)))
            skips.append(h)
            h = down(h)
        h = res(self.mid_block2, self.mid_attn(res(self.mid_block1, h)))
        for block1, block2, attn, up in self.ups:
            h = torch.cat([h, skips.pop()], dim=1)
            h = up(attn(res(block2, res(block1, h))))
        out = self.final_conv(h).transpose(1, 2)
        return out.reshape(*batch, *out.shape[-2:])


class ReturnPredictor(nn.Module):
    """The return predictor J(τ^i, i): the U-Net encoder with an MLP head (paper App. B.2).

    Diffuser's ``ValueFunction``: the down path (two residual blocks and a
    stride-2 down-sampling per level), two more residual blocks halving the
    channels, each down-sampled, then the flattened features with the step
    embedding through ``Linear → Mish → Linear(1)``. Trained on noised
    trajectories with their diffusion step (:class:`~torchrl_dadp.objectives.ReturnLoss`).

    Args:
        transition_dim (int): features per time step.
        horizon (int): window length (fixes the head's input size).

    Keyword Args:
        dim, dim_mults, kernel_size: as :class:`TemporalUnet`.

    Shapes:
        ``forward(x, t)``: ``x`` ``[*batch, horizon, transition_dim]`` → ``[*batch]``.

    Examples:
        >>> J = ReturnPredictor(6, 16, dim=8, dim_mults=(1, 4))
        >>> J(torch.randn(4, 16, 6), torch.zeros(4, dtype=torch.long)).shape
        torch.Size([4])
    """

    def __init__(
        self,
        transition_dim: int,
        horizon: int,
        *,
        dim: int = 32,
        dim_mults: Sequence[int] = (1, 2, 4, 8),
        kernel_size: int = 5,
    ):
        super().__init__()
        if (dim * dim_mults[-1]) % 32:
            # the extra blocks use a half and a quarter of the last channels, each GroupNorm(8)
            raise ValueError(
                f"dim * dim_mults[-1] must be a multiple of 32, got {dim * dim_mults[-1]}"
            )
        self.transition_dim = transition_dim
        self.horizon = horizon
        self.hparams = {
            "transition_dim": transition_dim,
            "horizon": horizon,
            "dim": dim,
            "dim_mults": list(dim_mults),
            "kernel_size": kernel_size,
        }
        dims = [transition_dim, *(dim * m for m in dim_mults)]
        self.time_mlp = _time_mlp(dim)
        self.blocks = nn.ModuleList()
        length = horizon
        for d_in, d_out in zip(dims[:-1], dims[1:]):
            self.blocks.append(
                nn.ModuleList(
                    [
                        ResidualTemporalBlock(d_in, d_out, dim, kernel_size),
                        ResidualTemporalBlock(d_out, d_out, dim, kernel_size),
                        nn.Conv1d(d_out, d_out, 3, 2, 1),
                    ]
                )
            )
            length = (length + 1) // 2
        mid = dims[-1]
        self.mid_block1 = ResidualTemporalBlock(mid, mid // 2, dim, kernel_size)
        self.mid_down1 = nn.Conv1d(mid // 2, mid // 2, 3, 2, 1)
        self.mid_block2 = ResidualTemporalBlock(mid // 2, mid // 4, dim, kernel_size)
        self.mid_down2 = nn.Conv1d(mid // 4, mid // 4, 3, 2, 1)
        length = (((length + 1) // 2) + 1) // 2
        fc_dim = mid // 4 * length
        self.final_block = nn.Sequential(
            nn.Linear(fc_dim + dim, fc_dim // 2), Mish(), nn.Linear(fc_dim // 2, 1)
        )

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if x.shape[-2] != self.horizon:
            raise ValueError(
                f"ReturnPredictor was built for horizon {self.horizon}, got {x.shape[-2]}"
            )
        h, t, batch = _flatten_batch(x, t, "ReturnPredictor", self.transition_dim)
        emb = self.time_mlp(t)
        for block1, block2, down in self.blocks:
            h = down(block2(block1(h, emb), emb))
        h = self.mid_down1(self.mid_block1(h, emb))
        h = self.mid_down2(self.mid_block2(h, emb))
        out = self.final_block(torch.cat([h.flatten(1), emb], dim=-1))
        return out.reshape(batch)
