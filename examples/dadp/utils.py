"""Factories for the DADP example (TorchRL sota-implementations layout)."""

from __future__ import annotations

from pathlib import Path

import torch
import tqdm
from hydra.utils import get_original_cwd

from torchrl_dadp.data import (
    GaussianNormalizer,
    LimitsNormalizer,
    load_offline_dataset,
    write_d4rl_hdf5,
)
from torchrl_dadp.envs import MAZES, make_locomotion_env, make_maze2d_env
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
)

# ====================================================================
# Data
# ----------------------------------------------------------------------


def make_dataset_path(cfg) -> Path:
    """The dataset file: ``cfg.data.source``, or one generated once into the cache."""
    if cfg.data.source is not None:
        return Path(cfg.data.source)
    cache = Path(get_original_cwd()) / cfg.data.cache
    if cfg.env.kind == "maze2d":
        path = cache / f"maze2d-{cfg.env.name}-{cfg.data.steps}-seed{cfg.data.seed}.hdf5"
        if not path.exists():
            from torchrl_dadp.data.generation.maze2d import generate_maze2d

            arrays, meta = generate_maze2d(cfg.env.name, steps=cfg.data.steps, seed=cfg.data.seed)
            write_d4rl_hdf5(path, arrays, metadata=meta)
        return path
    path = cache / f"{cfg.env.name}-{cfg.data.level}-{cfg.data.steps}-seed{cfg.data.seed}.hdf5"
    if not path.exists():
        from torchrl_dadp.data.generate import main as generate

        code = generate(
            [
                "locomotion",
                "--env",
                cfg.env.name,
                "--level",
                cfg.data.level,
                "--steps",
                str(cfg.data.steps),
                "--seed",
                str(cfg.data.seed),
                "--out",
                str(path),
            ]
        )
        if code:
            raise SystemExit(code)
    return path


def make_replay_buffer(cfg, path, batch_size: int | None = None):
    goal = (
        MAZES[cfg.env.name].eval_goal
        if cfg.env.kind == "maze2d" and cfg.data.goal_segmentation
        else None
    )
    return load_offline_dataset(
        path,
        horizon=cfg.data.horizon,
        batch_size=batch_size,
        pad=cfg.data.pad,
        maze2d_goal=goal,
        discount=cfg.return_model.discount,
        terminal_penalty=cfg.return_model.terminal_penalty,
    )


def make_normalizers(cfg, data):
    cls = LimitsNormalizer if cfg.data.normalizer == "limits" else GaussianNormalizer
    obs = cls.fit(data["observation"], in_keys=["observation", ("next", "observation")])
    act = cls.fit(data["action"], in_keys=["action"])
    return {"observation": obs, "action": act}


def normalized_batch(batch, normalizers):
    """Normalize a window batch in place (observation, next observation, action)."""
    obs, act = normalizers["observation"], normalizers["action"]
    batch["observation"] = obs.normalize(batch["observation"])
    batch["next", "observation"] = obs.normalize(batch["next", "observation"])
    batch["action"] = act.normalize(batch["action"])
    return batch


# ====================================================================
# Models
# ----------------------------------------------------------------------


def make_layout(data) -> TransitionLayout:
    return TransitionLayout(data["observation"].shape[-1], data["action"].shape[-1])


def make_diffusion(cfg, layout) -> TrajectoryDiffusion:
    d = cfg.diffusion
    net = TemporalUnet(layout.transition_dim, dim=d.dim, dim_mults=tuple(d.dim_mults))
    return TrajectoryDiffusion(
        net,
        layout,
        num_steps=d.num_steps,
        prediction_type=d.prediction_type,
        clip_denoised=d.clip_denoised,
    )


def make_return_predictor(cfg, layout) -> ReturnPredictor:
    r = cfg.return_model
    return ReturnPredictor(
        layout.transition_dim, cfg.data.horizon, dim=r.dim, dim_mults=tuple(r.dim_mults)
    )


def make_vae(cfg, kind: str, layout):
    cls = ForwardDynamicsVAE if kind == "forward" else InverseDynamicsVAE
    return cls(
        layout.observation_dim,
        layout.action_dim,
        hidden_dim=cfg.dynamics.hidden_dim,
        latent_dim=cfg.dynamics.latent_dim,
    )


# ====================================================================
# Training
# ----------------------------------------------------------------------


def train(loss, sample, *, steps: int, lr: float, keys, desc: str, logger=None, updater=None):
    """Adam on the sum of ``keys``; tqdm progress and logged losses every 50 steps."""
    optimizer = torch.optim.Adam(loss.parameters(), lr=lr)
    for step in tqdm.trange(steps, desc=desc):
        out = loss(sample())
        total = sum(out[k] for k in keys)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        if updater is not None:
            updater.step()
        if logger is not None and step % 50 == 0:
            logger.log_scalar(f"{desc}/loss", total.item(), step=step)


# ====================================================================
# Environment and planner
# ----------------------------------------------------------------------


def make_environment(cfg, seed: int):
    if cfg.env.kind == "maze2d":
        return make_maze2d_env(
            cfg.env.name,
            multi_goal=cfg.env.multi_goal,
            max_episode_steps=cfg.env.max_episode_steps,
            seed=seed,
        )
    return make_locomotion_env(cfg.env.name, seed=seed)


def make_planner(cfg, variant, model, normalizers, *, return_predictor=None, vaes=None):
    layout = model.layout
    energies = {k: DynamicsEnergy(v, layout) for k, v in (vaes or {}).items()}
    guide, pre_guide = make_guide(
        variant,
        return_predictor=return_predictor,
        forward_energy=energies.get("forward"),
        inverse_energy=energies.get("inverse"),
        process=model.process,
        alpha=cfg.guidance.alpha,
        lam=cfg.guidance.lam,
        beta=cfg.guidance.beta,
    )
    return DADPPlanner(
        model,
        horizon=cfg.data.horizon,
        guide=guide,
        pre_guide=pre_guide,
        return_predictor=return_predictor,
        num_candidates=cfg.planner.num_candidates,
        replan_every=cfg.planner.replan_every,
        action_mode=cfg.planner.action_mode,
        observation_normalizer=normalizers["observation"],
        action_normalizer=normalizers["action"],
        goal_key="desired_goal" if cfg.env.kind == "maze2d" else None,
        sampler=cfg.planner.sampler,
        num_sample_steps=cfg.planner.num_sample_steps,
    )


def score_name(cfg) -> str:
    if cfg.env.kind == "maze2d":
        return f"{'multi2d' if cfg.env.multi_goal else 'maze2d'}-{cfg.env.name}-pointmaze"
    return cfg.env.name
