"""The forward dynamics VAE as a TorchRL world model, for ``CEMPlanner`` / ``MPPIPlanner`` and imagined rollouts.

:func:`make_vae_world_model` builds a :class:`~torchrl.modules.WorldModelWrapper`
whose transition model is M_f (in raw units: it normalizes the observation and
action, predicts, and un-normalizes, through one :class:`~torchrl_dadp.normalization.Normalization`), and whose reward model is a known reward
function of the state (e.g. Maze2D's goal reward). :class:`VAEWorldModelEnv`
is a :class:`~torchrl.envs.model_based.ModelBasedEnvBase` over it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase
from torchrl.modules import WorldModelWrapper

from torchrl_dadp.modules.models.dynamics_vae import ForwardDynamicsVAE
from torchrl_dadp.normalization import as_normalization

__all__ = [
    "ForwardModelStep",
    "GoalReward",
    "ReturnAdvantage",
    "VAEWorldModelEnv",
    "make_vae_world_model",
]


class ForwardModelStep(nn.Module):
    """``s_{t+1} = M_f(s_t, a_t)`` in raw units: the state and action normalized, M_f's prediction
    de-normalized by ``normalization`` (a :class:`~torchrl_dadp.normalization.Normalization`, a
    ``{field: normalizer}`` mapping, or ``None``: raw units)."""

    def __init__(self, vae: ForwardDynamicsVAE, normalization=None):
        super().__init__()
        self.vae = vae
        self.normalization = as_normalization(normalization)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        norm = self.normalization
        nxt = self.vae.predict(
            norm.normalize("observation", observation), norm.normalize("action", action)
        )
        return norm.denormalize("observation", nxt)


class GoalReward(nn.Module):
    """Maze2D reward of a state: sparse ``1[‖(x, y) − goal‖ ≤ radius]`` or dense ``exp(−d)``."""

    def __init__(self, goal, *, radius: float = 0.5, dense: bool = False):
        super().__init__()
        self.register_buffer("goal", torch.as_tensor(goal, dtype=torch.float32))
        self.radius = radius
        self.dense = dense

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        d = (observation[..., : self.goal.numel()] - self.goal).norm(dim=-1, keepdim=True)
        return torch.exp(-d) if self.dense else (d <= self.radius).to(observation.dtype)


class ReturnAdvantage(TensorDictModuleBase):
    """``advantage[t] = Σ_{k ≥ t} γ^{k−t} r_k`` along the time dimension (MPPI's advantage without a critic)."""

    in_keys = [("next", "reward")]
    out_keys = ["advantage"]

    def __init__(self, gamma: float = 1.0):
        super().__init__()
        self.gamma = gamma

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        reward = tensordict.get(("next", "reward"))  # [..., time, 1]
        out = torch.zeros_like(reward)
        running = torch.zeros_like(reward[..., -1, :])
        for t in range(reward.shape[-2] - 1, -1, -1):
            running = reward[..., t, :] + self.gamma * running
            out[..., t, :] = running
        tensordict.set("advantage", out)
        return tensordict


def make_vae_world_model(
    vae: ForwardDynamicsVAE,
    reward: nn.Module,
    *,
    normalization=None,
) -> WorldModelWrapper:
    """A TorchRL world model: ``(observation, action) → observation`` by M_f, then ``observation → reward``."""
    transition = TensorDictModule(
        ForwardModelStep(vae, normalization),
        in_keys=["observation", "action"],
        out_keys=["observation"],
    )
    return WorldModelWrapper(
        transition, TensorDictModule(reward, in_keys=["observation"], out_keys=["reward"])
    )


class VAEWorldModelEnv(ModelBasedEnvBase):
    """An imagined env stepping the learned forward dynamics (for ``MPPIPlanner``, ``CEMPlanner``, ``env.rollout``).

    ``reset`` keeps the ``observation`` of the tensordict passed in (the
    planner's current state); without one it starts from zeros. ``env=`` (the real env) gives
    it that env's observation and action specs (shapes, dtypes, action bounds); otherwise
    ``observation_dim``, ``action_dim`` and the bounds ``action_low`` / ``action_high``.

    Examples:
        >>> vae = ForwardDynamicsVAE(4, 2)
        >>> env = VAEWorldModelEnv(make_vae_world_model(vae, GoalReward([0.0, 0.0])), 4, 2)
        >>> td = env.reset(TensorDict({"observation": torch.ones(4)}, []))
        >>> env.rollout(5, tensordict=td, auto_reset=False)["next", "observation"].shape
        torch.Size([5, 4])
    """

    def __init__(
        self,
        world_model: WorldModelWrapper,
        observation_dim: int | None = None,
        action_dim: int | None = None,
        *,
        env=None,
        action_low: float = -1.0,
        action_high: float = 1.0,
        device="cpu",
        batch_size=None,
    ):
        super().__init__(world_model, device=device, batch_size=batch_size)
        shape = self.batch_size
        if env is not None:  # the real env's observation and action specs (bounds, dtypes)
            if observation_dim is not None or action_dim is not None:
                raise ValueError("pass either env or observation_dim / action_dim, not both")
            observation = env.observation_spec["observation"]
            obs_spec = observation.clone().expand(*shape, *observation.shape[len(env.batch_size) :])
            action = env.action_spec
            act_spec = action.clone().expand(*shape, *action.shape[len(env.batch_size) :])
        elif observation_dim is None or action_dim is None:
            raise ValueError(
                "VAEWorldModelEnv needs env= (a real env) or observation_dim and action_dim"
            )
        else:
            obs_spec = Unbounded((*shape, observation_dim))
            act_spec = Bounded(action_low, action_high, (*shape, action_dim))
        self.observation_spec = Composite(observation=obs_spec.to(self.device), shape=shape)
        self.state_spec = Composite(observation=obs_spec.clone().to(self.device), shape=shape)
        self.action_spec = act_spec.to(self.device)
        self.reward_spec = Unbounded((*shape, 1), device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        batch = tensordict.batch_size if tensordict is not None else self.batch_size
        out = TensorDict({}, batch_size=batch, device=self.device)
        if tensordict is not None and "observation" in tensordict.keys():
            out.set("observation", tensordict.get("observation"))
        else:
            out.set(
                "observation",
                torch.zeros(
                    *batch,
                    *self.observation_spec["observation"].shape[len(self.batch_size) :],
                    device=self.device,
                ),
            )
        return out
