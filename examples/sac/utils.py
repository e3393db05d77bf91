"""Factories for the SAC example (TorchRL sota-implementations layout)."""

from __future__ import annotations

import torch
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, DoubleToFloat, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_dadp.data.generation.locomotion import make_sac_actor

# ====================================================================
# Environment
# ----------------------------------------------------------------------


def make_environment(cfg, seed_offset: int = 0):
    env = TransformedEnv(GymEnv(cfg.env.name), Compose(DoubleToFloat(), StepCounter(), RewardSum()))
    env.set_seed(cfg.env.seed + seed_offset)
    return env


# ====================================================================
# Model, loss, collector, buffer
# ----------------------------------------------------------------------


def make_sac_agent(cfg, env):
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    actor = make_sac_actor(obs_dim, act_dim, hidden_sizes=cfg.network.hidden_sizes)
    qnet = MLP(
        in_features=obs_dim + act_dim,
        out_features=1,
        num_cells=list(cfg.network.hidden_sizes),
        activation_class=nn.ReLU,
    )
    qvalue = ValueOperator(qnet, in_keys=["observation", "action"])
    with torch.no_grad():
        td = env.fake_tensordict()
        actor(td)
        qvalue(td)
    return actor, qvalue


def make_loss(cfg, actor, qvalue, action_spec):
    loss = SACLoss(
        actor,
        qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=cfg.optim.alpha_init,
        delay_qvalue=True,
        action_spec=action_spec,
    )
    loss.make_value_estimator(gamma=cfg.optim.gamma)
    return loss, SoftUpdate(loss, tau=cfg.optim.tau)


def make_optimizer(cfg, loss):
    return torch.optim.Adam(loss.parameters(), lr=cfg.optim.lr)


def make_collector(cfg, actor, done_frames: int = 0):
    """The training collector; ``done_frames`` > 0 continues a resumed run (fresh episodes, seeded
    ``env.seed + done_frames``, the remaining random and total frames)."""
    return Collector(
        lambda: make_environment(cfg, seed_offset=done_frames),
        actor,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=cfg.collector.total_frames - done_frames,
        init_random_frames=max(0, cfg.collector.init_random_frames - done_frames),
    )


def make_replay_buffer(cfg):
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.collector.total_frames),
        batch_size=cfg.replay_buffer.batch_size,
    )


# ====================================================================
# Resume
# ----------------------------------------------------------------------


def save_state(path, *, loss, optimizer, history, **progress) -> None:
    """Everything a resumed run needs, written atomically (a stop mid-write leaves the last state)."""
    from torchrl_dadp.files import save_torch_atomic

    state = {
        "loss": loss.state_dict(),
        "optimizer": optimizer.state_dict(),
        "rng": torch.get_rng_state(),
        # plain tensors and containers only: it loads without unpickling code
        "history": history.to_dict(),
        "history_size": history.numel(),
        **progress,
    }
    save_torch_atomic(state, path)


def load_state(path, cfg, loss, optimizer) -> dict:
    """Restore :func:`save_state`'s networks, optimizer and RNG into ``loss`` / ``optimizer``.

    The file is read with ``weights_only=True``: a crafted file in a run folder cannot run code."""
    from tensordict import TensorDict

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # an older state held pickled objects; a foreign file anything
        raise ValueError(
            f"{path}: not a SAC training state this version can read ({type(err).__name__}); "
            "use another run folder, or checkpoint.resume=false to start over"
        ) from err
    state["history"] = TensorDict(state["history"], batch_size=[state.pop("history_size")])
    saved = (state["env_name"], list(state["hidden_sizes"]))
    asked = (cfg.env.name, list(cfg.network.hidden_sizes))
    if saved != asked:
        raise ValueError(
            f"{path} holds a {saved[0]} run with hidden sizes {saved[1]}, not {asked[0]} with "
            f"{asked[1]}: use another run folder, or checkpoint.resume=false to start over"
        )
    loss.load_state_dict(state["loss"])
    optimizer.load_state_dict(state["optimizer"])
    torch.set_rng_state(state["rng"])
    return state


# ====================================================================
# Evaluation
# ----------------------------------------------------------------------


@torch.no_grad()
def evaluate(env, actor, episodes: int) -> list[float]:
    """Returns of ``episodes`` stochastic-policy episodes (the data-collection mode)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    returns = []
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(episodes):
            rollout = env.rollout(1000, actor, break_when_any_done=True)
            returns.append(rollout["next", "reward"].sum().item())
    return returns
