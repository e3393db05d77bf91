"""Episode boundaries of flat transition streams.

Offline datasets store transitions back to back. An episode ends at a step
whose ``("next", "done")`` flag is set (D4RL: ``terminals | timeouts``;
Minari: the last step of each stored episode). Diffuser re-cuts the Maze2D
stream, which is one long navigation run, at *goal departures* instead
(``maze2d_set_terminals`` in jannerm/diffuser): a new episode starts after a
step where the agent is within ``radius`` of the fixed evaluation goal and the
next step is not.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = [
    "episode_ids_from_ends",
    "episode_lengths",
    "episode_starts",
    "goal_departures",
]


def episode_ids_from_ends(ends: torch.Tensor) -> torch.Tensor:
    """Number the episodes of a stream whose last steps are flagged by ``ends``.

    The step after a flagged step starts a new episode; the final step of the
    stream always closes one.

    Args:
        ends (Tensor): boolean, shape ``[N]`` (or ``[N, 1]``).

    Returns:
        int64 tensor of shape ``[N]`` counting episodes from 0.

    Examples:
        >>> episode_ids_from_ends(torch.tensor([False, True, False, False, True]))
        tensor([0, 0, 1, 1, 1])
    """
    ends = ends.reshape(-1).to(torch.bool)
    ids = torch.zeros(ends.shape[0], dtype=torch.int64)
    if ends.numel() > 1:
        ids[1:] = torch.cumsum(ends[:-1].to(torch.int64), 0)
    return ids


def episode_starts(episode: torch.Tensor) -> torch.Tensor:
    """Boolean mask ``[N]`` of the first step of each episode of ``episode`` ids."""
    first = torch.ones_like(episode, dtype=torch.bool)
    first[1:] = episode[1:] != episode[:-1]
    return first


def episode_lengths(episode: torch.Tensor) -> torch.Tensor:
    """Lengths of the contiguous runs of equal ids in ``episode``, in stream order.

    Examples:
        >>> episode_lengths(torch.tensor([0, 0, 1, 1, 1, 2]))
        tensor([2, 3, 1])
    """
    if episode.numel() == 0:
        return torch.zeros(0, dtype=torch.int64)
    starts = episode_starts(episode).nonzero().squeeze(-1)
    bounds = torch.cat([starts, torch.tensor([episode.numel()])])
    return bounds.diff()


def goal_departures(
    positions: torch.Tensor, goal: Sequence[float] | torch.Tensor, *, radius: float = 0.5
) -> torch.Tensor:
    """Diffuser's Maze2D re-segmentation: steps after which the agent leaves the goal.

    Step ``t`` is flagged when ``‖p_t − goal‖ ≤ radius`` and
    ``‖p_{t+1} − goal‖ > radius`` (``maze2d_set_terminals``). The flags mark
    episode ends, like ``("next", "done")``.

    Args:
        positions (Tensor): agent positions, shape ``[N, 2]``.
        goal: the fixed evaluation goal ``(x, y)`` in the same frame.

    Keyword Args:
        radius (float): goal radius. Defaults to ``0.5`` (D4RL's).

    Examples:
        >>> p = torch.tensor([[0.0, 0.0], [0.9, 0.9], [1.0, 1.0], [3.0, 3.0], [1.0, 1.0]])
        >>> goal_departures(p, (1.0, 1.0)).tolist()
        [False, False, True, False, False]
    """
    goal = torch.as_tensor(goal, dtype=positions.dtype)
    if positions.ndim != 2 or positions.shape[-1] != goal.numel():
        raise ValueError(
            f"positions must have shape [N, {goal.numel()}] to match goal {goal.tolist()}, "
            f"got {list(positions.shape)}"
        )
    at_goal = (positions - goal).norm(dim=-1) <= radius
    leaves = torch.zeros_like(at_goal)
    leaves[:-1] = at_goal[:-1] & ~at_goal[1:]
    return leaves
