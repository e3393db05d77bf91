"""Factories for the DADP example (TorchRL sota-implementations layout)."""

from __future__ import annotations

import copy
import functools
import json
import logging
from pathlib import Path

import torch
from hydra.utils import get_original_cwd
from omegaconf import OmegaConf

from torchrl_dadp import runtime
from torchrl_dadp._checks import APP_RULES, check_settings, is_finite_non_negative
from torchrl_dadp.checkpoints import (
    check_named_planners,
    named_planner,
    save_diffusion_checkpoint,
    snapshot_path,
)
from torchrl_dadp.data import fit_normalizers, load_offline_dataset
from torchrl_dadp.data.generate import check_source, dataset_from_config
from torchrl_dadp.envs import KINDS, MAZES, EvalTask
from torchrl_dadp.files import check_file_name
from torchrl_dadp.loggers import check_logger_backend, make_stage_logger
from torchrl_dadp.modules import (
    VARIANTS,
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    PlannerSpec,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
)
from torchrl_dadp.modules import planner as planning
from torchrl_dadp.modules.planner import check_env_sizes
from torchrl_dadp.objectives import DiffuserEMA
from torchrl_dadp.runtime import resolve_device
from torchrl_dadp.trainers import (
    PlannerEvaluationHook,
    ResumableStage,
    SnapshotHook,
    data_statistics,
    settings_record,
)

# ====================================================================
# Data
# ----------------------------------------------------------------------


CHOICES = {
    "env.kind": KINDS,
    "data.normalizer": ("limits", "gaussian"),
    "diffusion.prediction_type": ("epsilon", "sample"),
    "diffusion.autocast": (None, "bfloat16", "float16"),
}


# this app's settings beside torchrl_dadp._checks.APP_RULES (the planner's: PlannerSpec.RULES)
RULES = {
    "eval.episodes": "count",
    "eval.every_episodes": "count?",
    "checkpoint_interval": "count",
    "data.horizon": "count",
}


def original_cwd() -> Path:
    """The directory the app was started in (Hydra's), or this one outside a Hydra run."""
    try:
        return Path(get_original_cwd())
    except ValueError:
        return Path.cwd()


def check_config(cfg) -> None:
    """Fail before any training on settings that would only fail at evaluation."""
    check_logger_backend(cfg.logger.backend)
    for key, allowed in CHOICES.items():
        value = OmegaConf.select(cfg, key)
        if value not in allowed:
            raise ValueError(f"{key}={value!r}: expected one of {list(allowed)}")
    check_env_config(cfg)
    if cfg.eval.tag:  # it names files: planner_<tag>.json, results_<tag>.md
        check_file_name(str(cfg.eval.tag), "eval.tag")
    make_planner_spec(cfg)  # the planner's settings, checked where they are defined
    check_settings(lambda key: OmegaConf.select(cfg, key), {**APP_RULES, **RULES})
    check_source(cfg.data.source, original_cwd())
    named = named_planners(cfg)  # raises on a bad entry of planners:
    for key in ("eval.variants", "eval.curve_variants"):
        unknown = [
            v for v in OmegaConf.select(cfg, key) or [] if v not in VARIANTS and v not in named
        ]
        if unknown:
            raise ValueError(
                f"{key}: unknown {unknown}; expected names from {list(VARIANTS)} or planners: {sorted(named)}"
            )
    for section in ("diffusion", "return_model", "dynamics"):
        for key in ("steps", "batch_size"):
            value = cfg[section][key]
            if not isinstance(value, int) or value < (0 if key == "steps" else 1):
                raise ValueError(f"{section}.{key}={value!r}: expected a positive integer")
    for key in ("diffusion.first_transition_weight", "diffusion.last_transition_weight"):
        value = OmegaConf.select(cfg, key, default=1.0)
        if not is_finite_non_negative(value):
            raise ValueError(f"{key}={value!r}: expected a finite non-negative number")
    if cfg.diffusion.get("start_relative") and cfg.diffusion.prediction_type != "sample":
        raise ValueError(
            "diffusion.start_relative=true needs diffusion.prediction_type=sample, got "
            f"{cfg.diffusion.prediction_type!r}"
        )
    snapshots = list(cfg.diffusion.get("snapshots") or [])
    if snapshots and (
        not all(isinstance(u, int) and 1 <= u <= cfg.diffusion.steps for u in snapshots)
        or len(set(snapshots)) != len(snapshots)
    ):
        raise ValueError(
            f"diffusion.snapshots={snapshots}: expected distinct update counts from 1 to "
            f"diffusion.steps={cfg.diffusion.steps}"
        )
    if cfg.data.horizon < 1 or cfg.data.horizon % 2 ** (len(cfg.diffusion.dim_mults) - 1):
        raise ValueError(
            f"data.horizon={cfg.data.horizon}: expected a positive multiple of "
            f"{2 ** (len(cfg.diffusion.dim_mults) - 1)} (the U-Net halves it "
            f"{len(cfg.diffusion.dim_mults) - 1} times for dim_mults={list(cfg.diffusion.dim_mults)})"
        )


def check_env_config(cfg) -> None:
    """``env:`` names an env this process can build (an unknown maze or Gymnasium id, or a
    factory that does not import, fails with its key: :class:`EvalTask`'s checks), and a user's
    own env (``env.kind`` gym / custom) comes with its data and its goal conditioning."""
    if cfg.env.kind in ("gym", "custom"):
        what = "a Gymnasium id" if cfg.env.kind == "gym" else "a factory 'package.module:function'"
        if not cfg.env.name:
            raise ValueError(f"env.name: env.kind={cfg.env.kind} needs {what}")
        if cfg.data.source is None:
            raise ValueError(
                f"data.source: env.kind={cfg.env.kind} has no data generator; name a D4RL-format "
                "HDF5 file, d4rl:<name> or minari:<id>"
            )
        goal = cfg.env.get("goal_key")
        if bool(cfg.diffusion.condition_on_goal) != (goal is not None):
            raise ValueError(
                f"diffusion.condition_on_goal={cfg.diffusion.condition_on_goal} with "
                f"env.goal_key={goal!r}: a goal is inpainted as s_T only when the model is "
                "trained on it (set both, or neither)"
            )
    # the env itself, and a missing or bad episode length
    if EvalTask.from_config(cfg).max_steps < 1:
        raise ValueError(f"env.max_episode_steps={cfg.env.max_episode_steps}: expected >= 1")


def check_task_env(cfg, layout) -> None:
    """Before any training: the evaluation env passes TorchRL's ``check_env_specs`` and its
    observation, goal and action sizes are the dataset's (``layout``). The check's random
    actions draw from forked RNGs: the run's training draws what it drew without the check."""
    import random

    import numpy as np

    states = random.getstate(), np.random.get_state()
    with torch.random.fork_rng(devices=[]):
        try:
            _check_task_env(cfg, layout)
        finally:
            random.setstate(states[0])
            np.random.set_state(states[1])


def _check_task_env(cfg, layout) -> None:
    from torchrl.envs.utils import check_env_specs

    task = EvalTask.from_config(cfg)
    env = task.make_env(0)
    try:
        try:
            check_env_specs(env)
        except (AssertionError, RuntimeError, KeyError) as err:
            raise ValueError(
                f"env {cfg.env.name!r}: TorchRL's check_env_specs fails: {err}"
            ) from err
        goal = make_planner_spec(cfg).goal_key
        check_env_sizes(layout, env, goal_key=goal, task=f"the dataset {cfg.data.source}")
    finally:
        env.close()


def make_device(cfg) -> torch.device:
    """``device``: ``auto`` (CUDA when available, else the CPU), ``cpu``, ``cuda``, ``cuda:1``, ..."""
    return resolve_device(cfg.get("device", "cpu"))


def make_dataset_path(cfg) -> Path:
    """The dataset file: ``cfg.data.source``, or one generated once into the cache."""
    return dataset_from_config(cfg, original_cwd())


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
        maze=cfg.env.name if cfg.env.kind == "maze2d" else None,
        maze2d_frame=cfg.data.get("frame", "auto"),
    )


def make_normalization(cfg, data):
    """``data.normalizer`` (``limits`` or ``gaussian``) fitted per field on the transitions."""
    kind = "limits" if cfg.data.normalizer == "limits" else "gaussian"
    fields = ("observation", "action")
    return fit_normalizers(data, dict.fromkeys(fields, kind))


# ====================================================================
# Models
# ----------------------------------------------------------------------


def make_layout(data) -> TransitionLayout:
    return TransitionLayout(data["observation"].shape[-1], data["action"].shape[-1])


def make_diffusion(cfg, layout) -> TrajectoryDiffusion:
    d = cfg.diffusion
    net = TemporalUnet(
        layout.transition_dim,
        dim=d.dim,
        dim_mults=tuple(d.dim_mults),
        attention=bool(d.get("attention", False)),
    )
    return TrajectoryDiffusion(
        net,
        layout,
        num_steps=d.num_steps,
        prediction_type=d.prediction_type,
        clip_denoised=d.clip_denoised,
        start_relative=bool(d.get("start_relative", False)),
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


def check_finished_stages(cfg, layout, rb, normalization) -> None:
    """Before any stage trains: every finished stage must match the config
    (``check_reused``) and today's data ``rb`` (``check_trained_on``), and every
    interrupted stage's trainer state the config and the data's digest."""
    from torchrl_dadp.checkpoints import (
        load_diffusion_checkpoint,
        load_dynamics_checkpoint,
        load_return_checkpoint,
    )
    from torchrl_dadp.objectives import ReturnLoss

    def diffusion(path):
        model, saved, _ = load_diffusion_checkpoint(path)
        return model, data_statistics(saved)

    def vae(kind):
        def load(path):
            model, saved, _ = load_dynamics_checkpoint(path, kind=kind)
            return model, data_statistics(saved)

        return load

    def return_model(path):
        model, target, *_ = load_return_checkpoint(path)
        return model, data_statistics({}, target)

    fitted = data_statistics(normalization)
    checks = {  # stage: (load -> (module, saved statistics), the config's module, today's statistics)
        "diffusion": (diffusion, lambda: make_diffusion(cfg, layout), lambda: fitted),
        "forward": (vae("forward"), lambda: make_vae(cfg, "forward", layout), lambda: fitted),
        "inverse": (vae("inverse"), lambda: make_vae(cfg, "inverse", layout), lambda: fitted),
    }
    if cfg.return_model.enabled:
        checks["return"] = (
            return_model,
            lambda: make_return_predictor(cfg, layout),
            lambda: data_statistics({}, ReturnLoss.fit_target(rb.transitions["return_to_go"])),
        )
    for stage in STAGES:
        load, build, today = checks.get(stage, (None, None, None))
        make_stage(cfg, stage, rb.digest()).check(
            load=load, build=build, today=today, dataset=rb.metadata["source"]
        )


STAGES = {  # stage: (its config section, its name in the log and on its progress bar)
    "forward": ("dynamics", "forward VAE"),
    "inverse": ("dynamics", "inverse VAE"),
    "return": ("return_model", "return predictor J"),
    "diffusion": ("diffusion", "diffusion model"),
}


def stage_settings(cfg, stage: str, dataset: str) -> dict:
    """What a stage's trainer state depends on: its config section, the data (its settings and
    ``dataset``, the transitions' :meth:`~torchrl_dadp.data.OfflineReplayBuffer.digest`) and the task."""
    section = _plain(cfg[STAGES[stage][0]])
    section.pop("snapshots", None)  # what is saved along the way, not what is trained
    out = settings_record(section, _plain(cfg.data), _plain(cfg.env), dataset)
    if stage == "return":  # J is trained on the diffusion process's noise levels
        out["diffusion_num_steps"] = cfg.diffusion.num_steps
    return out


def _plain(section) -> dict:
    return OmegaConf.to_container(section, resolve=True)


# ====================================================================
# Training
# ----------------------------------------------------------------------


def make_ema(cfg, loss) -> DiffuserEMA:
    """The diffusion model's EMA on Diffuser's schedule (``diffusion.ema_*``)."""
    d = cfg.diffusion
    return DiffuserEMA(
        loss,
        eps=d.ema_decay,
        update_every=int(d.get("ema_update_every", 1)),
        start_step=int(d.get("ema_start_step", 0)),
    )


def make_logger(cfg, stage: str):
    """One TorchRL logger per stage (CSV with headers by default; ``logger.backend=tensorboard|wandb``)."""
    return make_stage_logger(cfg.logger.backend, f"{cfg.logger.exp_name}_{stage}")


def make_training_evaluation(cfg, loss, normalization, *, return_predictor=None, vaes=None):
    """Every ``eval.every`` diffusion updates: the EMA model as each planner of ``eval.curve_variants``
    (``diffuser``, ``dadp-f``, ``dadp-i``: a score-vs-updates curve of the ablation), evaluated on
    ``eval.every_episodes`` episodes at once (logged as ``<variant>/score``). ``[]`` when ``eval.every``
    is 0."""
    if not cfg.eval.every:
        return []
    task = EvalTask.from_config(cfg)

    def policy_of(variant):
        def policy(trainer):
            model = copy.deepcopy(loss.diffusion_model)
            model.load_state_dict(loss.ema_state_dict())
            return make_planner(
                cfg,
                variant,
                model.eval(),
                normalization,
                return_predictor=return_predictor,
                vaes=vaes,
            )

        return policy

    return [
        PlannerEvaluationHook(
            policy_of(variant),
            functools.partial(task.make_env, None),
            interval=cfg.eval.every,
            num_episodes=cfg.eval.every_episodes,
            max_steps=task.max_steps,
            score_name=task.score_name,
            seed=cfg.eval.seed,
            name=variant,
        )
        for variant in cfg.eval.curve_variants
    ]


def make_snapshots(cfg, loss, normalization) -> list:
    """At each update count of ``diffusion.snapshots``: the EMA model saved as
    ``checkpoints/snapshots/diffusion_<count>.pt`` (:func:`~torchrl_dadp.load_planner`'s
    ``snapshot=``): the points of a compute curve from one run. ``[]`` when none is listed."""
    updates = list(cfg.diffusion.get("snapshots") or [])  # checked by check_config
    if not updates:
        return []

    def save(update):
        path = snapshot_path("checkpoints", update)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_diffusion_checkpoint(
            path,
            loss.diffusion_model,
            ema_state=loss.ema_state_dict(),
            normalization=normalization,
            extra={"update": update},
        )

    return [SnapshotHook(save, updates)]


def save_curve(hooks, path="curve.json") -> None:
    """The score-vs-updates curve of the hooks of :func:`make_training_evaluation`: JSON and a plot."""
    if not hooks:
        return
    curve = {
        h.name: [
            {"update": step, "score": s["score_mean"], "se": s["score_se"]} for step, s in h.history
        ]
        for h in hooks
    }
    tmp = Path(f"{path}.tmp")
    tmp.write_text(json.dumps(curve, indent=1) + "\n")
    tmp.replace(path)
    plot_curve(curve, Path(path).with_suffix(".png"))


def plot_curve(curve: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, points in curve.items():
        x = [p["update"] for p in points]
        y = [p["score"] for p in points]
        se = [p["se"] if p["se"] == p["se"] else 0.0 for p in points]
        ax.errorbar(x, y, yerr=se, marker="o", capsize=3, label=name)
    ax.set_xlabel("diffusion updates")
    ax.set_ylabel("normalized score")
    ax.legend()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)


def make_stage(cfg, stage: str, dataset: str) -> ResumableStage:
    """The resumable ``stage`` of this run (``checkpoints/<stage>.pt``, its trainer state beside
    it); ``dataset`` is the training data's digest, recorded with the state (:func:`stage_settings`)."""
    return ResumableStage(
        Path("checkpoints"),
        stage,
        settings=stage_settings(cfg, stage, dataset),
        title=STAGES[stage][1],
        log=logging.getLogger("dadp"),
    )


def train_stage(
    cfg,
    stage: ResumableStage,
    loss,
    rb,
    normalization,
    section,
    *,
    ema=None,
    windows=True,
    evaluation=None,
    validation=None,
):
    """Train ``loss`` in a TorchRL Trainer; its state is saved every ``checkpoint_interval``
    updates and resumed from there after an interruption (:meth:`ResumableStage.train`).
    ``section`` is the stage's config (``batch_size``, ``steps``, ``lr``, optionally
    ``gradient_accumulate_every`` and ``autocast``); ``batch_size`` counts windows of
    ``data.horizon`` steps, or transitions with ``windows=False``."""
    autocast = section.get("autocast")
    return stage.train(
        loss,
        rb,
        device=next(loss.parameters()).device,
        batch_size=section.batch_size,
        horizon=cfg.data.horizon if windows else None,
        steps=section.steps,
        lr=section.lr,
        normalization=normalization,
        target_updater=ema,
        logger=make_logger(cfg, stage.name),
        log_interval=cfg.logger.log_interval,
        save_interval=cfg.checkpoint_interval,
        clip_norm=cfg.optim.clip_norm,
        gradient_accumulate_every=int(section.get("gradient_accumulate_every", 1)),
        autocast_dtype=None if autocast is None else getattr(torch, autocast),
        evaluation=evaluation,
        validation=validation,
    )


# ====================================================================
# Environment and planner
# ----------------------------------------------------------------------


def plan_check_table(checks: dict) -> str:
    """The simulator check of every variant's plans as a Markdown table."""
    maze = all("wall_state_share" in c for c in checks.values())
    head = [
        "variant",
        "plans",
        "sim MSE raw",
        "sim MSE norm.",
        "sim E norm.",
        "E_F (VAE)",
        "E_I (VAE)",
    ]
    if maze:
        head += ["in a wall", "crossing a wall", "success", "time to goal"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def f(c, key, fmt):
        return format(c[key], fmt) if key in c else "–"

    for variant, c in checks.items():
        diverged = c.get("non_finite_plans", 0)
        cells = [
            variant,
            str(c["plans"]) + (f" (+{diverged} diverged)" if diverged else ""),
            f(c, "sim_mse_raw", ".4g"),
            f(c, "sim_mse_normalized", ".4g"),
        ]
        cells += [
            f(c, "sim_e_normalized", ".4g"),
            f(c, "vae_e_forward", ".4g"),
            f(c, "vae_e_inverse", ".4g"),
        ]
        if maze:
            cells += [f(c, "wall_state_share", ".1%"), f(c, "wall_crossing_share", ".1%")]
            cells += [f(c, "success_rate", ".0%"), f(c, "mean_time_to_goal", ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def named_planners(cfg, spec: PlannerSpec | None = None) -> dict:
    """``planners:`` of the config, checked against ``spec`` (default: the config's):
    ``{name: {"variant": ..., "changes": {...}}}``."""
    entries = cfg.get("planners")
    if entries is not None and not isinstance(entries, dict):
        entries = OmegaConf.to_container(entries, resolve=True)
    return check_named_planners(make_planner_spec(cfg) if spec is None else spec, entries)


# the config's sections that hold PlannerSpec fields, each under its own name (the spec's other
# fields come from data.horizon, env.kind and eval.seed)
PLANNER_SECTIONS = {
    "planner": (
        "num_candidates",
        "replan_every",
        "action_mode",
        "follow_gains",
        "lookahead",
        "warm_start",
        "inverse_index",
        "goal_speed",
        "goal_hold",
        "goal_arrival",
        "sampler",
        "num_sample_steps",
        "eta",
    ),
    "guidance": ("alpha", "lam", "beta", "beta_forward", "beta_inverse", "compile", "energy_dtype"),
    # the options of the aligned variants beyond Eq. 19 (docs/alignment.md); "diffuser" never
    # uses them: it stays the ablation
    "alignment": (
        "schedule",
        "gate_steps",
        "max_variance",
        "guide_target",
        "n_guide_steps",
        "final_step",
        "max_shift",
        "rollout",
        "rollout_steps",
        "rollout_mix",
        "projection_steps",
        "projection_lr",
        "projection_beta",
        "projection_proximity",
        "projection_hold",
        "ranking",
    ),
}
PLANNER_SCHEMA = "planner_schema"


def register_planner_schema() -> None:
    """The ``planner:``, ``guidance:`` and ``alignment:`` sections as a Hydra structured config
    of :class:`PlannerSpec`'s fields and defaults (``config.yaml``'s defaults list names it), so
    that every setting can be overridden by name and a config file lists only what it changes.
    Values are not retyped (``Any``): :class:`PlannerSpec` checks them."""
    import dataclasses
    from typing import Any

    from hydra.core.config_store import ConfigStore

    defaults = {f.name: f.default for f in dataclasses.fields(PlannerSpec)}

    def entry(name):
        value = defaults[name]
        if isinstance(value, tuple):
            return dataclasses.field(default_factory=lambda v=value: list(v))
        return dataclasses.field(default=value)

    # a dict of structured sections (not one dataclass), so the rest of config.yaml stays open
    schema = {
        section: dataclasses.make_dataclass(
            f"{section.title()}Config", [(key, Any, entry(key)) for key in keys]
        )
        for section, keys in PLANNER_SECTIONS.items()
    }
    ConfigStore.instance().store(name=PLANNER_SCHEMA, node=schema)


def make_planner_spec(cfg) -> PlannerSpec:
    """The planner settings of an app config (saved as ``checkpoints/planner.json``): every entry
    of ``planner:``, ``guidance:`` and ``alignment:`` is the :class:`PlannerSpec` field of its
    name (a setting the config leaves out keeps the spec's default; an unknown name fails with
    the known ones), with ``data.horizon``, ``env.kind`` / ``env.goal_key`` (Maze2D, and a user's
    env with a goal, plan to ``desired_goal``) and
    ``eval.seed``. A value out of its range fails with its config key. Works on an OmegaConf
    config or nested dicts."""
    entries, where = {}, {}
    for name in PLANNER_SECTIONS:
        section = _section(cfg, name) if name != "alignment" or cfg.get(name) is not None else {}
        entries.update(section)
        where.update({key: f"{name}.{key}" for key in section})
    seed = _section(cfg, "eval")["seed"]
    entries.update(
        horizon=_section(cfg, "data")["horizon"],
        goal_key=_goal_key(_section(cfg, "env")),
        seed=runtime.eval_seed(seed, cfg["seed"] if seed is None else 0),
    )
    where.update(horizon="data.horizon", seed="eval.seed")
    try:
        return PlannerSpec.from_dict(entries)
    except ValueError as err:  # "name=value: expected ..." -> "section.name=value: expected ..."
        field, _, rest = str(err).partition("=")
        raise ValueError(f"{where[field]}={rest}" if field in where else str(err)) from None


def _goal_key(env: dict) -> str | None:
    """The planner's goal entry: Maze2D's ``desired_goal``; a user's env's goal (``env.goal_key``)
    is renamed to it by its evaluation env."""
    if env["kind"] == "maze2d" or env.get("goal_key") is not None:
        return "desired_goal"
    return None


def _section(cfg, name: str) -> dict:
    """``cfg[name]`` as a plain dict (OmegaConf sections resolved)."""
    section = cfg.get(name)
    if section is None:
        raise KeyError(f"planner settings: the config has no {name!r} section")
    if not isinstance(section, dict):
        section = OmegaConf.to_container(section, resolve=True)
    return section


def make_planner(
    cfg, variant, model, normalization, *, return_predictor=None, vaes=None, action_spec=None
):
    """``variant``'s planner (a variant or a name of ``planners:``) as
    :func:`torchrl_dadp.load_planner` rebuilds it from the run folder (``action_spec``: the env's,
    whose bounds clamp the actions)."""
    spec = make_planner_spec(cfg)
    spec, variant = named_planner(spec, named_planners(cfg, spec), variant)
    return planning.make_planner(
        spec,
        variant,
        model,
        normalization,
        return_predictor=return_predictor,
        vaes=vaes,
        action_spec=action_spec,
    )
