"""Factories for the dynamics-VAE example."""

from __future__ import annotations

from pathlib import Path

from hydra.utils import get_original_cwd

from torchrl_dadp.data import fit_normalizers, load_offline_dataset
from torchrl_dadp.data.generate import cached_dataset
from torchrl_dadp.modules import ForwardDynamicsVAE, InverseDynamicsVAE
from torchrl_dadp.objectives import DynamicsVAELoss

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


def make_normalization(cfg, data) -> dict:
    """The DADP app's normalization of the task (``data.normalizer``: ``auto`` is ``limits`` for the
    mazes, ``gaussian`` for MuJoCo), fitted on the whole dataset."""
    kind = cfg.data.normalizer
    if kind == "auto":
        kind = "limits" if parse_task(cfg.data.task)[0] == "maze2d" else "gaussian"
    if kind not in ("limits", "gaussian"):
        raise ValueError(f"data.normalizer={kind!r}: expected auto, limits or gaussian")
    fields = ("observation", "action")
    return fit_normalizers(data, dict.fromkeys(fields, kind))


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
