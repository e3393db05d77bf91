"""Forward and inverse dynamics VAEs, M_f and M_i (paper §3.4, Eqs. 10–15; App. B.3, C.3).

Each VAE encodes its input ``x`` into a 32-dim Gaussian latent (three-layer
ReLU MLP, hidden 256, outputs mean and log-std) and decodes ``z`` into a
Gaussian over the target ``y`` (three-layer MLP, mean and log-std):
``q_φ(z | x)``, ``p_ψ(y | z)``, prior ``N(0, I)`` (Eq. 10).

* :class:`ForwardDynamicsVAE`: ``x = (s_t, a_t)``, ``y = s_{t+1}`` (Eq. 11).
* :class:`InverseDynamicsVAE`: ``x = (s_t, s_{t+1})``, ``y = a_t`` (Eq. 14).

**Mean predictor** (Eqs. 12, 15; open point 4): the encoder sees only ``x``,
so ``M(x) = decoder mean at z = E[q(z | x)]`` — the mode of the posterior,
deterministic and smooth, which is what guidance differentiates.
**Residual option** (forward model, on by default): the decoder predicts
``s_{t+1} − s_t`` and ``M_f(s, a) = s + μ_ψ(z)``; M_f is still a predictor
of ``s_{t+1}`` (Eq. 12) and every loss and energy uses ``s_{t+1}``.
Both models work in the diffusion model's normalized space (open point 5).
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["DynamicsVAE", "ForwardDynamicsVAE", "InverseDynamicsVAE", "VAEOutput"]


def _mlp(in_dim: int, out_dim: int, hidden: int, layers: int) -> nn.Sequential:
    mods: list[nn.Module] = []
    dim = in_dim
    for _ in range(layers - 1):
        mods += [nn.Linear(dim, hidden), nn.ReLU()]
        dim = hidden
    mods.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*mods)


class VAEOutput(dict):
    """``z_mean``, ``z_log_std``, ``z`` (reparameterized), ``y_mean``, ``y_log_std``."""


class DynamicsVAE(nn.Module):
    """A Gaussian VAE from inputs ``x`` to targets ``y``: ``q(z|x)``, ``p(y|z)``.

    Args:
        input_dim (int): size of ``x``.
        target_dim (int): size of ``y``.

    Keyword Args:
        hidden_dim (int): Defaults to ``256``.
        latent_dim (int): Defaults to ``32``.
        num_layers (int): linear layers in the encoder and in the decoder. Defaults to ``3``.
        log_std_range (tuple): clamp for both log-stds. Defaults to ``(-10, 2)``.
    """

    kind = "generic"

    def __init__(
        self,
        input_dim: int,
        target_dim: int,
        *,
        hidden_dim: int = 256,
        latent_dim: int = 32,
        num_layers: int = 3,
        log_std_range: tuple[float, float] = (-10.0, 2.0),
    ):
        super().__init__()
        for name, value in (
            ("input_dim", input_dim),
            ("target_dim", target_dim),
            ("latent_dim", latent_dim),
        ):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        self.input_dim, self.target_dim, self.latent_dim = input_dim, target_dim, latent_dim
        self.hparams = {
            "hidden_dim": hidden_dim,
            "latent_dim": latent_dim,
            "num_layers": num_layers,
            "log_std_range": list(log_std_range),
        }
        self.log_std_range = log_std_range
        self.encoder = _mlp(input_dim, 2 * latent_dim, hidden_dim, num_layers)
        self.decoder = _mlp(latent_dim, 2 * target_dim, hidden_dim, num_layers)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``q(z|x)``: its mean and clamped log-std."""
        mean, log_std = self.encoder(x).chunk(2, dim=-1)
        return mean, log_std.clamp(*self.log_std_range)

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``p(y|z)``: its mean and clamped log-std."""
        mean, log_std = self.decoder(z).chunk(2, dim=-1)
        return mean, log_std.clamp(*self.log_std_range)

    def forward(self, x: torch.Tensor, *, generator: torch.Generator | None = None) -> VAEOutput:
        """Encode, sample ``z = μ + σ·ε`` (reparameterization), decode."""
        z_mean, z_log_std = self.encode(x)
        eps = torch.randn(
            z_mean.shape, generator=generator, device=z_mean.device, dtype=z_mean.dtype
        )
        z = z_mean + z_log_std.exp() * eps
        y_mean, y_log_std = self.decode(z)
        return VAEOutput(
            z_mean=z_mean, z_log_std=z_log_std, z=z, y_mean=y_mean, y_log_std=y_log_std
        )

    def decoded_mean(self, x: torch.Tensor) -> torch.Tensor:
        """Decoder mean at the posterior mean ``z = E[q(z|x)]``."""
        return self.decode(self.encode(x)[0])[0]

    def decoded_variance(
        self, x: torch.Tensor, *, num_samples: int = 0, generator=None
    ) -> torch.Tensor:
        """Predictive variance of the decoder's target space.

        ``num_samples=0``: the decoder variance at ``z = E[q(z|x)]``; otherwise
        the law of total variance over ``num_samples`` latent draws,
        ``E_z[σ²(z)] + Var_z[μ(z)]`` (for uncertainty weighting of the energy).
        """
        z_mean, z_log_std = self.encode(x)
        if num_samples == 0:
            return (2 * self.decode(z_mean)[1]).exp()
        eps = torch.randn(
            (num_samples, *z_mean.shape), generator=generator, device=x.device, dtype=x.dtype
        )
        means, log_stds = self.decode(z_mean + z_log_std.exp() * eps)
        return (2 * log_stds).exp().mean(0) + means.var(0, correction=0)

    @staticmethod
    def gaussian_nll(y: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        """``−log N(y; mean, σ²)`` summed over the last dimension."""
        return (
            0.5 * ((y - mean) / log_std.exp()) ** 2 + log_std + 0.5 * math.log(2 * math.pi)
        ).sum(-1)

    @staticmethod
    def kl_to_prior(z_mean: torch.Tensor, z_log_std: torch.Tensor) -> torch.Tensor:
        """``KL(N(μ, σ²) ‖ N(0, I))`` summed over the latent dimension."""
        return 0.5 * (z_mean**2 + (2 * z_log_std).exp() - 1 - 2 * z_log_std).sum(-1)


class ForwardDynamicsVAE(DynamicsVAE):
    """M_f: ``(s_t, a_t) → s_{t+1}`` (Eqs. 11–13).

    Examples:
        >>> vae = ForwardDynamicsVAE(4, 2)
        >>> s, a = torch.randn(5, 4), torch.randn(5, 2)
        >>> vae.predict(s, a).shape
        torch.Size([5, 4])
    """

    kind = "forward"

    def __init__(self, observation_dim: int, action_dim: int, *, residual: bool = True, **kwargs):
        super().__init__(observation_dim + action_dim, observation_dim, **kwargs)
        self.observation_dim, self.action_dim = observation_dim, action_dim
        self.residual = residual
        self.hparams.update(
            observation_dim=observation_dim, action_dim=action_dim, residual=residual
        )

    def inputs_targets(self, observation, action, next_observation):
        """``(x, y_decoder)`` for training: ``y`` is ``s' − s`` when residual."""
        x = torch.cat([observation, action], dim=-1)
        y = next_observation - observation if self.residual else next_observation
        return x, y

    def to_prediction(self, decoded: torch.Tensor, observation, action) -> torch.Tensor:
        """``s_{t+1}`` from the decoded target (``s + Δ`` when residual)."""
        return observation + decoded if self.residual else decoded

    def predict(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The mean predictor ``M_f(s_t, a_t) ≈ s_{t+1}`` (Eq. 12)."""
        return self.to_prediction(
            self.decoded_mean(torch.cat([observation, action], -1)), observation, action
        )

    def energy_residual(self, observation, action, next_observation) -> torch.Tensor:
        """``M_f(s_t, a_t) − s_{t+1}``, the per-step residual of E^F (Eq. 16)."""
        return self.predict(observation, action) - next_observation


class InverseDynamicsVAE(DynamicsVAE):
    """M_i: ``(s_t, s_{t+1}) → a_t`` (Eqs. 14–15).

    Examples:
        >>> vae = InverseDynamicsVAE(4, 2)
        >>> vae.predict(torch.randn(5, 4), torch.randn(5, 4)).shape
        torch.Size([5, 2])
    """

    kind = "inverse"

    def __init__(self, observation_dim: int, action_dim: int, **kwargs):
        super().__init__(2 * observation_dim, action_dim, **kwargs)
        self.observation_dim, self.action_dim = observation_dim, action_dim
        self.hparams.update(observation_dim=observation_dim, action_dim=action_dim)

    def inputs_targets(self, observation, action, next_observation):
        """``(x, y)`` for training: ``x = (s_t, s_{t+1})``, ``y = a_t``."""
        return torch.cat([observation, next_observation], dim=-1), action

    def to_prediction(self, decoded, observation, action):
        """``a_t``: the decoded target itself."""
        return decoded

    def predict(self, observation: torch.Tensor, next_observation: torch.Tensor) -> torch.Tensor:
        """The mean predictor ``M_i(s_t, s_{t+1}) ≈ a_t`` (Eq. 15)."""
        return self.decoded_mean(torch.cat([observation, next_observation], -1))

    def energy_residual(self, observation, action, next_observation) -> torch.Tensor:
        """``M_i(s_t, s_{t+1}) − a_t``, the per-step residual of E^I (Eq. 17)."""
        return self.predict(observation, next_observation) - action
