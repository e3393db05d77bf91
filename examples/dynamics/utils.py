"""Factories for the dynamics-VAE example."""

from __future__ import annotations

from pathlib import Path

from hydra.utils import get_original_cwd
from omegaconf import OmegaConf

from torchrl_dadp._checks import APP_RULES, check_settings
from torchrl_dadp.data import fit_normalizers, load_offline_dataset
from torchrl_dadp.data.generate import cached_dataset, check_source, resolve_source
from torchrl_dadp.loggers import check_logger_backend
from torchrl_dadp.modules import ForwardDynamicsVAE, InverseDynamicsVAE
from torchrl_dadp.objectives import DynamicsVAELoss

# ====================================================================
# Data
# ----------------------------------------------------------------------


# this app's settings beside torchrl_dadp._checks.APP_RULES
RULES = {
    "data.steps": "count",
    "data.seed": "seed",
    "data.test_fraction": "open_fraction",
    "dynamics.hidden_dim": "count",
    "dynamics.latent_dim": "count",
    "dynamics.kl_weight": "non_negative",
    "dynamics.mse_weight": "non_negative",
    "dynamics.residual": "bool",
    "dynamics.validation_interval": "count",
    "optim.lr": "positive",
    "optim.batch_size": "count",
    "optim.steps": "count",
}
NORMALIZERS = ("auto", "limits", "gaussian")


def check_config(cfg) -> None:
    """The whole config, before any work (the app's first call): one ``ValueError`` (or a
    ``FileNotFoundError`` for ``data.source``) naming the first bad key."""
    check_logger_backend(cfg.logger.backend)
    check_settings(lambda key: OmegaConf.select(cfg, key), {**APP_RULES, **RULES})
    if cfg.data.normalizer not in NORMALIZERS:
        raise ValueError(
            f"data.normalizer={cfg.data.normalizer!r}: expected one of {list(NORMALIZERS)}"
        )
    parse_task(cfg.data.task)  # it names the normalizer (auto) and the paper's row
    if cfg.data.source is not None:
        check_source(cfg.data.source, get_original_cwd())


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
    if source is not None:  # relative to where the app was started (Hydra runs in the run folder)
        source = resolve_source(source, get_original_cwd())
    else:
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
