"""Return targets for the return predictor J (paper App. C.2; Diffuser's ``ValueDataset``)."""

from __future__ import annotations

import torch

__all__ = ["discounted_returns"]


def discounted_returns(
    reward: torch.Tensor,
    episode: torch.Tensor,
    *,
    discount: float = 0.99,
    terminated: torch.Tensor | None = None,
    terminal_penalty: float = 0.0,
) -> torch.Tensor:
    """Discounted return from every step to the end of its episode.

    ``R_t = Σ_{k=t}^{end} discount^{k-t} r_k``, where ``end`` is the last step
    of ``t``'s episode (not a horizon cut). When the episode ends by a true
    termination, ``terminal_penalty`` is added to its last reward, as
    Diffuser does with ``termination_penalty=-100``.

    The recurrence ``R_t = r_t + discount·c_t·R_{t+1}`` (``c_t = 0`` at an
    episode end) is solved by a log-depth parallel scan in float64, so a
    million steps take a fraction of a second.

    Args:
        reward (Tensor): shape ``[N]`` or ``[N, 1]``.
        episode (Tensor): int episode ids ``[N]``, contiguous per episode.

    Keyword Args:
        discount (float): Defaults to ``0.99``.
        terminated (Tensor, optional): bool ``[N]`` / ``[N, 1]``, True on
            terminal steps.
        terminal_penalty (float): added to the reward of terminal steps.
            Defaults to ``0.0``.

    Returns:
        float32 tensor with the shape of ``reward``.

    Examples:
        >>> r = torch.tensor([1.0, 1.0, 1.0, 5.0])
        >>> discounted_returns(r, torch.tensor([0, 0, 0, 1]), discount=0.5)
        tensor([1.7500, 1.5000, 1.0000, 5.0000])
    """
    if not 0.0 <= discount <= 1.0:
        raise ValueError(f"discount must be in [0, 1], got {discount}")
    shape = reward.shape
    a = reward.reshape(-1).to(torch.float64).clone()
    episode = episode.reshape(-1)
    if episode.shape != a.shape:
        raise ValueError(f"reward has {a.numel()} steps but episode has {episode.numel()}")
    if terminated is not None and terminal_penalty:
        a = a + terminal_penalty * terminated.reshape(-1).to(torch.float64)
    n = a.numel()
    # R_t = a_t + b_t * R_{t+s}: start with s = 1, b_t = discount within an episode.
    b = torch.full_like(a, discount)
    if n:
        b[-1] = 0.0
        b[:-1] *= (episode[1:] == episode[:-1]).to(torch.float64)
    step = 1
    while step < n:
        # Right-hand sides are fresh tensors, so no slice is read after it is written.
        a[:-step] = a[:-step] + b[:-step] * a[step:]
        b[:-step] = b[:-step] * b[step:]
        b[-step:] = 0.0
        step *= 2
    return a.to(torch.float32).reshape(shape)
