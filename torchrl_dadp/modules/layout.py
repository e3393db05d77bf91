"""The transition layout: how (observation, action) steps are packed into one trajectory tensor."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

__all__ = ["Inpainting", "TransitionLayout"]


@dataclass
class Inpainting:
    """Conditioning by inpainting: ``x ← where(mask, values, x)`` (Diffuser's ``apply_conditioning``).

    ``mask`` (bool) and ``values`` broadcast against ``[*batch, horizon, transition_dim]``.
    """

    mask: torch.Tensor
    values: torch.Tensor

    def apply(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` with the conditioned entries replaced by their values (s_0, and s_T when given)."""
        return torch.where(self.mask, self.values.to(x.dtype), x)


@dataclass(frozen=True)
class TransitionLayout:
    """Packing of a window ``τ = (s_0, a_0, …, s_{H-1}, a_{H-1})`` into ``[*batch, horizon, transition_dim]``.

    ``order="action_first"`` (default) is Diffuser's ``[action | observation]``;
    ``"observation_first"`` is CleanDiffuser's ``[observation | action]``. Every
    module that splits a trajectory goes through this one object.

    Examples:
        >>> layout = TransitionLayout(observation_dim=4, action_dim=2)
        >>> x = layout.pack(torch.ones(3, 8, 4), torch.zeros(3, 8, 2))
        >>> x.shape, x[0, 0].tolist()
        (torch.Size([3, 8, 6]), [0.0, 0.0, 1.0, 1.0, 1.0, 1.0])
        >>> obs, act = layout.unpack(x)
        >>> obs.shape, act.shape
        (torch.Size([3, 8, 4]), torch.Size([3, 8, 2]))
    """

    observation_dim: int
    action_dim: int
    order: Literal["action_first", "observation_first"] = "action_first"

    def __post_init__(self):
        if self.observation_dim < 1 or self.action_dim < 1:
            raise ValueError(
                f"observation_dim and action_dim must be positive, got {self.observation_dim}, {self.action_dim}"
            )
        if self.order not in ("action_first", "observation_first"):
            raise ValueError(
                f"order must be 'action_first' or 'observation_first', got {self.order!r}"
            )

    @property
    def transition_dim(self) -> int:
        """The channels of a plan (observation plus action size)."""
        return self.observation_dim + self.action_dim

    @property
    def observation_slice(self) -> slice:
        """The channels of the observation in a packed transition."""
        if self.order == "action_first":
            return slice(self.action_dim, self.transition_dim)
        return slice(0, self.observation_dim)

    @property
    def action_slice(self) -> slice:
        """The channels of the action in a packed transition."""
        if self.order == "action_first":
            return slice(0, self.action_dim)
        return slice(self.observation_dim, self.transition_dim)

    def check_vae(self, vae, *, kind: str | None = None, name: str = "VAE") -> None:
        """Raise unless ``vae`` is a dynamics VAE (of ``kind``, when given) of this layout's dims."""
        if kind is None and getattr(vae, "kind", None) not in ("forward", "inverse"):
            raise ValueError(
                f"expected a forward or inverse dynamics VAE, got kind {getattr(vae, 'kind', None)!r}"
            )
        if kind is not None and getattr(vae, "kind", None) != kind:
            article = "an" if kind[0] in "aeiou" else "a"
            raise ValueError(
                f"{name} must be {article} {kind} dynamics VAE, got {type(vae).__name__}"
            )
        if (vae.observation_dim, vae.action_dim) != (self.observation_dim, self.action_dim):
            raise ValueError(
                f"{name} dims (observation {vae.observation_dim}, action {vae.action_dim}) do not "
                f"match the layout's ({self.observation_dim}, {self.action_dim})"
            )

    def pack(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[..., transition_dim]`` from observation and action (this layout's order)."""
        if observation.shape[-1] != self.observation_dim or action.shape[-1] != self.action_dim:
            raise ValueError(
                f"expected observation [..., {self.observation_dim}] and action [..., {self.action_dim}], "
                f"got {list(observation.shape)} and {list(action.shape)}"
            )
        parts = (action, observation) if self.order == "action_first" else (observation, action)
        return torch.cat(parts, dim=-1)

    def unpack(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(observation, action)`` of packed transitions ``x``."""
        return x[..., self.observation_slice], x[..., self.action_slice]

    def inpainting(
        self,
        horizon: int,
        *,
        observation: torch.Tensor | None = None,
        goal: torch.Tensor | None = None,
        goal_index: torch.Tensor | None = None,
    ) -> Inpainting:
        """Constraints C of Eq. 20: ``s_0 = observation`` and, if given, ``s_{H-1} = goal``.

        ``goal`` may cover the first ``k ≤ observation_dim`` observation
        entries (e.g. Maze2D's ``(x, y)``, or ``(x, y, 0, 0)`` as Diffuser).
        ``goal_index`` (``[*batch]`` integers in ``[1, H−1]``; an option beside the paper's
        ``s_{H-1}``) places the goal earlier, row by row: ``s_j = goal`` for every
        ``j ≥ goal_index`` (reached there and held), as goal-aware replanning asks when the
        goal is nearer than the horizon (:class:`~torchrl_dadp.modules.PlanProposal`'s
        ``goal_speed`` / ``goal_hold``).
        Returns masks and values that broadcast against ``[*batch, horizon, transition_dim]``.

        Examples:
            >>> layout = TransitionLayout(2, 1)
            >>> c = layout.inpainting(4, goal=torch.ones(2, 2), goal_index=torch.tensor([1, 3]))
            >>> c.mask[..., 1].int().tolist()  # s_j's first entry conditioned, per row
            [[0, 1, 1, 1], [0, 0, 0, 1]]
        """
        ref = observation if observation is not None else goal
        if ref is None:
            raise ValueError("inpainting needs an observation, a goal, or both")
        batch = ref.shape[:-1]
        mask = torch.zeros(horizon, self.transition_dim, dtype=torch.bool, device=ref.device)
        values = torch.zeros(
            *batch, horizon, self.transition_dim, dtype=ref.dtype, device=ref.device
        )
        start = self.observation_slice.start
        if observation is not None:
            if observation.shape[-1] != self.observation_dim:
                raise ValueError(
                    f"observation must have {self.observation_dim} entries, got {observation.shape[-1]}"
                )
            mask[0, self.observation_slice] = True
            values[..., 0, self.observation_slice] = observation
        if goal_index is not None and goal is None:
            raise ValueError("goal_index needs a goal")
        if goal is not None:
            k = goal.shape[-1]
            if k > self.observation_dim:
                raise ValueError(
                    f"goal has {k} entries, more than observation_dim={self.observation_dim}"
                )
            if goal_index is None:
                mask[horizon - 1, start : start + k] = True
                values[..., horizon - 1, start : start + k] = goal
            else:
                goal_index = torch.as_tensor(goal_index, device=ref.device)
                if goal_index.shape != batch:
                    raise ValueError(
                        f"goal_index of shape {list(goal_index.shape)}: expected the batch shape "
                        f"{list(batch)}"
                    )
                if bool(((goal_index < 1) | (goal_index > horizon - 1)).any()):
                    raise ValueError(
                        f"goal_index must be in [1, horizon - 1 = {horizon - 1}], got "
                        f"{goal_index.min().item()}..{goal_index.max().item()}"
                    )
                held = torch.arange(horizon, device=ref.device) >= goal_index[..., None]
                mask = mask.expand(*batch, horizon, self.transition_dim).clone()
                mask[..., start : start + k] |= held[..., None]
                values[..., start : start + k] = torch.where(
                    held[..., None], goal[..., None, :], values[..., start : start + k]
                )
        return Inpainting(mask, values)
