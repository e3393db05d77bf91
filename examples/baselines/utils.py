"""Factories for the offline baselines (TorchRL sota-implementations layout): TorchRL's own
IQL, CQL, TD3+BC, BC, diffusion-policy (``DiffusionActor`` + ``DiffusionBCLoss``) and Flow
Q-Learning (``FQLLoss``) losses, and MPPI and CEM through TorchRL's ``MPPIPlanner`` /
``CEMPlanner`` over the learned forward VAE -- on the DADP example's dataset, evaluated on the
same episodes."""

from __future__ import annotations

import torch
from hydra.utils import get_original_cwd
from omegaconf import OmegaConf
from tensordict.nn import (
    InteractionType,
    NormalParamExtractor,
    TensorDictModule,
    TensorDictModuleBase,
    TensorDictSequential,
    set_interaction_type,
)
from torch import nn
from torchrl.modules import (
    MLP,
    DiffusionActor,
    FlowMatchingPolicy,
    OneStepPolicy,
    ProbabilisticActor,
    TanhModule,
    TanhNormal,
    ValueOperator,
)
from torchrl.objectives import (
    BCLoss,
    CQLLoss,
    DiffusionBCLoss,
    FQLLoss,
    IQLLoss,
    SoftUpdate,
    TD3BCLoss,
)

from torchrl_dadp._checks import APP_RULES, check_settings
from torchrl_dadp.data import fit_normalizers, load_offline_dataset
from torchrl_dadp.data.generate import check_source, dataset_from_config
from torchrl_dadp.envs import MAZES, EvalTask
from torchrl_dadp.loggers import check_logger_backend
from torchrl_dadp.modules import (
    ForwardDynamicsVAE,
    GoalReward,
    ReturnAdvantage,
    VAEWorldModelEnv,
    make_vae_world_model,
)
from torchrl_dadp.objectives import DynamicsVAELoss
from torchrl_dadp.trainers import OptimizerGroup, settings_record

ALGOS = ("iql", "cql", "td3bc", "bc", "diffusion_bc", "fql", "mppi", "cem")
PLANNERS = ("mppi", "cem")  # MPC over the learned forward VAE: Maze2D's known goal reward

# this app's settings beside torchrl_dadp._checks.APP_RULES; each algorithm's own (algo.*) below
RULES = {
    "optim.steps": "count",
    "optim.batch_size": "count",
    "optim.lr": "positive",
    "optim.gamma": "unit",
    "optim.tau": "fraction",
    "network.hidden": "count",
    "network.layers": "count",
    "eval.episodes": "count",
    "eval.seed": "seed?",  # null: 1000 * seed
    "checkpoint_interval": "count",
}
# the planners' budget and their forward VAE (MPPI's temperature besides)
_PLANNER_RULES = {
    "algo.vae_hidden": "count",
    "algo.vae_latent": "count",
    "algo.kl_weight": "non_negative",
    "algo.vae_steps": "count",
    "algo.vae_batch_size": "count",
    "algo.vae_lr": "positive",
    "algo.planning_horizon": "count",
    "algo.optim_steps": "count",
    "algo.num_candidates": "count",
    "algo.top_k": "count",
}
ALGO_RULES = {
    "iql": {"algo.expectile": "open_fraction", "algo.temperature": "positive"},
    "diffusion_bc": {"algo.num_steps": "count", "algo.sample": "bool"},
    "fql": {
        "algo.alpha": "non_negative",
        "algo.flow_steps": "count",
        "algo.normalize_q_loss": "bool",
    },
    "mppi": {**_PLANNER_RULES, "algo.temperature": "positive"},
    "cem": _PLANNER_RULES,
}


def check_config(cfg) -> None:
    """The whole config, before any work (the app's first call, after ``eval.seed`` is
    resolved): one ``ValueError`` naming the first bad key."""
    check_logger_backend(cfg.logger.backend)
    if cfg.algo.name not in ALGOS:
        raise ValueError(f"algo.name={cfg.algo.name!r}: expected one of {list(ALGOS)}")
    rules = {**APP_RULES, **RULES, **ALGO_RULES.get(cfg.algo.name, {})}
    check_settings(lambda key: OmegaConf.select(cfg, key), rules)
    if cfg.algo.name in PLANNERS:
        check_planner_task(cfg)
    if cfg.algo.name == "fql" and cfg.algo.q_aggregation not in ("mean", "min"):
        raise ValueError(f"algo.q_aggregation={cfg.algo.q_aggregation!r}: expected mean or min")
    check_single_task(cfg)
    EvalTask.from_config(cfg)  # an env this process can build
    try:
        root = get_original_cwd()
    except ValueError:  # outside a Hydra run (a composed config)
        root = "."
    check_source(cfg.data.source, root)


def check_single_task(cfg) -> None:
    """The baselines' networks see the observation only: Multi2D is refused."""
    if cfg.env.multi_goal:
        raise ValueError(
            "env.multi_goal=true: the baselines are single-task (their networks see the "
            "observation only); Multi2D needs goal-conditioned networks"
        )


def check_planner_task(cfg) -> None:
    """MPPI and CEM plan with a known reward: Maze2D's goal reward, nothing else."""
    if cfg.env.kind != "maze2d":
        raise ValueError(
            f"algo={cfg.algo.name} needs a known reward model; it is provided for Maze2D (the "
            f"goal reward), not for env.kind={cfg.env.kind!r}"
        )


# ====================================================================
# Data and evaluation task
# ----------------------------------------------------------------------


def trainer_settings(cfg, rb) -> dict:
    """What a baseline's trainer state depends on (checked before resuming it): the optimizer
    section (its ``steps`` may grow), the algorithm, the networks, the data (its settings and the
    transitions' digest: a finished run on an earlier file of the same name is refused) and the task."""
    sections = {
        **OmegaConf.to_container(cfg.optim, resolve=True),
        "algo": OmegaConf.to_container(cfg.algo, resolve=True),
        "network": OmegaConf.to_container(cfg.network, resolve=True),
    }
    data, env = (OmegaConf.to_container(c, resolve=True) for c in (cfg.data, cfg.env))
    return settings_record(sections, data, env, rb.digest())


def make_replay_buffer(cfg):
    """Single transitions of the same file the DADP example trains on (same cache, name, seed)."""
    check_single_task(cfg)
    return load_offline_dataset(
        dataset_from_config(cfg, get_original_cwd()),
        batch_size=cfg.optim.batch_size,
        maze=cfg.env.name if cfg.env.kind == "maze2d" else None,
        maze2d_frame=cfg.data.get("frame", "auto"),
    )


# ====================================================================
# Networks and losses
# ----------------------------------------------------------------------


def _mlp(cfg, in_features, out_features, device=None):
    return MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=[cfg.network.hidden] * cfg.network.layers,
        activation_class=nn.ReLU,
        device=device,
    )


class SampledPolicy(TensorDictModuleBase):
    """``policy`` run under ``RANDOM`` interaction whatever the caller's (``algo.sample=true``):
    the diffusion policy's reverse chain sampled from Gaussian noise, as Diffusion Policy samples,
    instead of TorchRL's deterministic chain from a zero latent under the evaluation's
    ``DETERMINISTIC``."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy
        self.in_keys, self.out_keys = policy.in_keys, policy.out_keys

    def forward(self, tensordict):
        with set_interaction_type(InteractionType.RANDOM):
            return self.policy(tensordict)


def make_stochastic_actor(cfg, obs_dim, action_spec):
    """TanhNormal actor, deterministic (its mode) when evaluated; on the action spec's device."""
    net = nn.Sequential(
        _mlp(cfg, obs_dim, 2 * action_spec.shape[-1], action_spec.device), NormalParamExtractor()
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={
            "low": action_spec.space.low,
            "high": action_spec.space.high,
            "tanh_loc": False,
        },
        default_interaction_type=InteractionType.DETERMINISTIC,
        return_log_prob=False,
    )


def make_deterministic_actor(cfg, obs_dim, action_spec):
    """MLP → tanh squashed into the action bounds (TD3+BC, BC)."""
    net = TensorDictModule(
        _mlp(cfg, obs_dim, action_spec.shape[-1], action_spec.device),
        in_keys=["observation"],
        out_keys=["param"],
    )
    squash = TanhModule(
        in_keys=["param"],
        out_keys=["action"],
        low=action_spec.space.low,
        high=action_spec.space.high,
    )
    return TensorDictSequential(net, squash)


def make_loss(cfg, obs_dim, action_spec, device=None):
    """``(loss, policy, target_updater)`` for ``cfg.algo.name``, every network on ``device``."""
    name, a = cfg.algo.name, cfg.algo
    action_spec = action_spec.to(device or "cpu")
    device = action_spec.device
    act_dim = action_spec.shape[-1]
    qvalue = ValueOperator(
        _mlp(cfg, obs_dim + act_dim, 1, device), in_keys=["observation", "action"]
    )
    if name in ("iql", "cql"):
        actor = make_stochastic_actor(cfg, obs_dim, action_spec)
        if name == "iql":
            value = ValueOperator(_mlp(cfg, obs_dim, 1, device), in_keys=["observation"])
            loss = IQLLoss(
                actor,
                qvalue,
                value,
                num_qvalue_nets=2,
                temperature=a.temperature,
                expectile=a.expectile,
                loss_function="l2",
            )
        else:
            loss = CQLLoss(
                actor,
                qvalue,
                temperature=a.temperature,
                min_q_weight=a.min_q_weight,
                with_lagrange=False,
                loss_function="l2",
                action_spec=action_spec,
            )
        loss.make_value_estimator(gamma=cfg.optim.gamma)
        return loss, actor, SoftUpdate(loss, tau=cfg.optim.tau)
    actor = make_deterministic_actor(cfg, obs_dim, action_spec)
    if name == "td3bc":
        loss = TD3BCLoss(
            actor,
            qvalue,
            action_spec=action_spec,
            num_qvalue_nets=2,
            alpha=a.alpha,
            policy_noise=a.policy_noise,
            noise_clip=a.noise_clip,
            loss_function="l2",
        )
        loss.make_value_estimator(gamma=cfg.optim.gamma)
        return loss, actor, SoftUpdate(loss, tau=cfg.optim.tau)
    if name == "bc":
        return BCLoss(actor, loss_function="l2"), actor, None
    low, high = action_spec.space.low, action_spec.space.high
    if name == "diffusion_bc":
        # TorchRL's own score MLP; its raw DDPM output is projected onto the bounds (safe=True)
        diffusion = DiffusionActor(
            act_dim, obs_dim, num_steps=a.num_steps, spec=action_spec, safe=True
        ).to(device)
        policy = SampledPolicy(diffusion) if a.get("sample", False) else diffusion
        return DiffusionBCLoss(diffusion), policy, None
    if name == "fql":
        flow = FlowMatchingPolicy(
            _mlp(cfg, obs_dim + act_dim + 1, act_dim, device),
            act_dim,
            num_steps=a.flow_steps,
            low=low,
            high=high,
        )
        one_step = OneStepPolicy(
            _mlp(cfg, obs_dim + act_dim, act_dim, device), act_dim, low=low, high=high
        )
        loss = FQLLoss(
            flow,
            one_step,
            qvalue,
            num_qvalue_nets=2,
            alpha=a.alpha,
            q_aggregation=a.q_aggregation,
            normalize_q_loss=a.normalize_q_loss,
        )
        loss.make_value_estimator(gamma=cfg.optim.gamma)
        return loss, one_step, SoftUpdate(loss, tau=cfg.optim.tau)
    raise ValueError(f"unknown algo {name!r}; expected one of {ALGOS}")


def make_optimizer_groups(cfg, loss):
    """``(groups, target_every)``: one Adam per network as TorchRL's sota scripts (``None`` for BC).

    * IQL (``sota-implementations/iql``): actor, Q and V, each its Adam (``actor_lr``,
      ``qvalue_lr``, ``value_lr``); targets every update.
    * CQL (``sota-implementations/cql``): actor (``loss_actor``), critic (``loss_qvalue`` +
      ``loss_cql``) and the entropy temperature (``loss_alpha``), ``actor_lr`` / ``critic_lr`` /
      ``alpha_lr``. ``loss_actor_bc`` (the sota script's BC warm start) is not trained.
    * TD3+BC (``sota-implementations/td3_bc``): critic every update, actor and the target networks
      every ``policy_delay`` updates (``policy_update_delay: 2``), Adam eps ``adam_eps``.
    """
    a = cfg.algo

    def adam(params, lr, eps=1e-8):
        params = list(params)
        return torch.optim.Adam(
            params, lr=lr, eps=eps, fused=all(p.is_floating_point() for p in params) or None
        )

    def params(name):
        return getattr(loss, f"{name}_network_params").values(True, True)

    if a.name == "iql":
        groups = [
            OptimizerGroup("actor", ("loss_actor",), adam(params("actor"), a.actor_lr)),
            OptimizerGroup("qvalue", ("loss_qvalue",), adam(params("qvalue"), a.qvalue_lr)),
            OptimizerGroup("value", ("loss_value",), adam(params("value"), a.value_lr)),
        ]
        return groups, 1
    if a.name == "cql":
        groups = [
            OptimizerGroup("actor", ("loss_actor",), adam(params("actor"), a.actor_lr)),
            OptimizerGroup(
                "critic", ("loss_qvalue", "loss_cql"), adam(params("qvalue"), a.critic_lr)
            ),
            OptimizerGroup("alpha", ("loss_alpha",), adam([loss.log_alpha], a.alpha_lr)),
        ]
        return groups, 1
    if a.name == "td3bc":
        groups = [
            OptimizerGroup(
                "critic", ("loss_qvalue",), adam(params("qvalue"), a.critic_lr, a.adam_eps)
            ),
            OptimizerGroup(
                "actor",
                ("loss_actor",),
                adam(params("actor"), a.actor_lr, a.adam_eps),
                every=a.policy_delay,
            ),
        ]
        return groups, a.policy_delay
    return None, 1


# ====================================================================
# MPPI over the learned forward VAE
# ----------------------------------------------------------------------


def make_mppi(cfg, rb, vae_steps_fn, real_env):
    """TorchRL's ``MPPIPlanner`` (``algo=mppi``) or ``CEMPlanner`` (``algo=cem``) in an imagined
    env stepping M_f (trained here on the same data), scored by the known Maze2D goal reward
    (dense: minus the distance to the goal)."""
    from torchrl.modules import CEMPlanner, MPPIPlanner

    check_planner_task(cfg)
    data = rb.transitions
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    normalization = fit_normalizers(data, {"observation": "gaussian", "action": "gaussian"})
    vae = ForwardDynamicsVAE(
        obs_dim, act_dim, hidden_dim=cfg.algo.vae_hidden, latent_dim=cfg.algo.vae_latent
    )
    vae_steps_fn(DynamicsVAELoss(vae, kl_weight=cfg.algo.kl_weight), normalization)
    vae = vae.cpu()  # trained on the app's device; the planner runs on the CPU beside the simulator
    goal = torch.as_tensor(MAZES[cfg.env.name].eval_goal, dtype=torch.float32)
    world = make_vae_world_model(
        vae,
        GoalReward(goal, dense=True),
        normalization=normalization,
    )
    env = VAEWorldModelEnv(world, env=real_env)  # the real env's specs
    budget = dict(
        planning_horizon=cfg.algo.planning_horizon,
        optim_steps=cfg.algo.optim_steps,
        num_candidates=cfg.algo.num_candidates,
        top_k=cfg.algo.top_k,
    )
    if cfg.algo.name == "cem":
        return CEMPlanner(env, **budget)
    return MPPIPlanner(env, ReturnAdvantage(), temperature=cfg.algo.temperature, **budget)
