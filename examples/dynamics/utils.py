"""Factories for the dynamics-VAE example."""

from __future__ import annotations

from pathlib import Path

from hydra.utils import get_original_cwd
from tensordict import TensorDict

from torchrl_dadp.data import GaussianNormalizer, load_offline_dataset, write_d4rl_hdf5
from torchrl_dadp.data.generation.maze2d import generate_maze2d
from torchrl_dadp.modules import ForwardDynamicsVAE, InverseDynamicsVAE
from torchrl_dadp.objectives import DynamicsVAELoss
from torchrl_dadp.trainers import make_adam

# ====================================================================
# Data
# ----------------------------------------------------------------------


def make_dataset(cfg):
    """The transitions: ``cfg.data.source``, or a generated (cached) Maze2D file."""
    source = cfg.data.source
    if source is None:
        cache = Path(get_original_cwd()) / cfg.data.cache
        source = cache / f"maze2d-{cfg.data.maze}-{cfg.data.steps}-seed{cfg.data.seed}.hdf5"
        if not source.exists():
            arrays, meta = generate_maze2d(cfg.data.maze, steps=cfg.data.steps, seed=cfg.data.seed)
            write_d4rl_hdf5(source, arrays, metadata=meta)
    return load_offline_dataset(source).transitions


def split(data, test_fraction: float):
    n = data.shape[0]
    cut = int(round(n * (1 - test_fraction)))
    return data[:cut], data[cut:]


def make_normalizers(train):
    return GaussianNormalizer.fit(train["observation"]), GaussianNormalizer.fit(train["action"])


def normalized(data, obs_norm, act_norm):
    return TensorDict(
        {
            "observation": obs_norm.normalize(data["observation"]),
            "action": act_norm.normalize(data["action"]),
            ("next", "observation"): obs_norm.normalize(data["next", "observation"]),
        },
        data.shape,
    )


# ====================================================================
# Models and losses
# ----------------------------------------------------------------------


def make_vae(cfg, kind: str, observation_dim: int, action_dim: int):
    kwargs = dict(hidden_dim=cfg.dynamics.hidden_dim, latent_dim=cfg.dynamics.latent_dim)
    if kind == "forward":
        return ForwardDynamicsVAE(
            observation_dim, action_dim, residual=cfg.dynamics.residual, **kwargs
        )
    return InverseDynamicsVAE(observation_dim, action_dim, **kwargs)


def make_loss(cfg, vae):
    return DynamicsVAELoss(
        vae, kl_weight=cfg.dynamics.kl_weight, mse_weight=cfg.dynamics.mse_weight
    )


def make_optimizer(cfg, loss):
    return make_adam(loss.parameters(), lr=cfg.optim.lr)
