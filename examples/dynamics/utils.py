"""Factories for the dynamics-VAE example."""

from __future__ import annotations

from pathlib import Path

from hydra.utils import get_original_cwd

from torchrl_dadp.data import GaussianNormalizer, load_offline_dataset
from torchrl_dadp.data.generate import cached_dataset
from torchrl_dadp.modules import ForwardDynamicsVAE, InverseDynamicsVAE
from torchrl_dadp.objectives import DynamicsVAELoss
from torchrl_dadp.trainers import make_adam

# ====================================================================
# Data
# ----------------------------------------------------------------------


LOCOMOTION = {"hopper": "Hopper-v5", "walker2d": "Walker2d-v5", "halfcheetah": "HalfCheetah-v5"}


def parse_task(task: str) -> tuple[str, str, str]:
    """``(kind, name, level)`` of ``maze2d-<maze>`` or ``<env>-<level>`` (``hopper-medium-replay``)."""
    head, _, rest = task.partition("-")
    if head == "maze2d" and rest:
        return "maze2d", rest, ""
    if head in LOCOMOTION and rest in (
        "random",
        "medium",
        "medium-replay",
        "medium-expert",
        "expert",
    ):
        return "locomotion", LOCOMOTION[head], rest
    raise ValueError(
        f"data.task={task!r}: expected maze2d-<umaze|medium|large> or "
        f"<{'|'.join(LOCOMOTION)}>-<medium|medium-replay|medium-expert|random|expert>"
    )


def make_dataset(cfg):
    """The transitions: ``cfg.data.source``, or ``cfg.data.task`` generated once into the cache
    (MuJoCo levels need the env's SAC actors, shipped for Hopper-v5, or ``data.run``)."""
    source = cfg.data.source
    if source is None:
        kind, name, level = parse_task(cfg.data.task)
        source = cached_dataset(
            kind,
            name,
            cache=Path(get_original_cwd()) / cfg.data.cache,
            steps=cfg.data.steps,
            seed=cfg.data.seed,
            level=level or "medium",
            run=cfg.data.get("run"),
        )
    return load_offline_dataset(source).transitions


def split(data, test_fraction: float):
    n = data.shape[0]
    cut = int(round(n * (1 - test_fraction)))
    return data[:cut], data[cut:]


def make_normalizers(train):
    return GaussianNormalizer.fit(train["observation"]), GaussianNormalizer.fit(train["action"])


def normalized(data, obs_norm, act_norm):
    """The transitions in the VAEs' space: the normalizers applied as TorchRL transforms."""
    td = data.select("observation", "action", ("next", "observation"))
    td = obs_norm.to_transform(in_keys=["observation", ("next", "observation")])(td)
    return act_norm.to_transform(in_keys=["action"])(td)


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
