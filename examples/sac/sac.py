"""SAC on a Gymnasium MuJoCo env with TorchRL's SACLoss, Collector, replay buffer and SoftUpdate.

    python examples/sac/sac.py env.name=Hopper-v5 collector.total_frames=300000

Every ``checkpoint.every_frames`` frames it evaluates the stochastic policy,
saves ``checkpoints/actor_<frames>.pt`` and ``index.json`` (frames, returns),
and rewrites ``replay.hdf5`` (D4RL format: every transition collected so far,
in order): the inputs of the ``medium`` / ``medium-replay`` / ``medium-expert``
generators (``python -m torchrl_dadp.data.generate locomotion ...``).

It also writes ``state.pt`` there (networks, target networks, temperature,
optimizer, RNG, every transition so far): running the same command again in
the same folder resumes from the last checkpoint (``checkpoint.resume=false``
starts over). A resumed run starts new episodes at the resume point (the
collector's envs are not saved) and reseeds them with ``env.seed + frames``,
so it is not bit-identical to an uninterrupted run; ``index.json`` records
every resume (``resumed_at``).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import hydra
import torch
import tqdm

from torchrl_dadp.data import (
    d4rl_arrays_from_transitions,
    load_offline_dataset,
    normalized_score,
    write_d4rl_hdf5,
)
from torchrl_dadp.data.generation.locomotion import save_actor_checkpoint, write_index
from torchrl_dadp.loggers import make_stage_logger

STATE = "state.pt"


@hydra.main(config_path="", config_name="config", version_base="1.3")
def main(cfg):
    import utils

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.env.seed)
    logger = make_stage_logger(cfg.logger.backend, cfg.logger.exp_name)

    eval_env = utils.make_environment(cfg, seed_offset=10_000)
    actor, qvalue = utils.make_sac_agent(cfg, eval_env)
    loss, target_update = utils.make_loss(cfg, actor, qvalue, eval_env.action_spec)
    optimizer = utils.make_optimizer(cfg, loss)
    buffer = utils.make_replay_buffer(cfg)

    ckpt_dir = Path("checkpoints")
    ckpt_dir.mkdir(exist_ok=True)
    index: list[dict] = []
    history = []

    frames = 0
    next_ckpt = cfg.checkpoint.every_frames
    wall_offset = 0.0
    traj_offset = 0
    resumed = {}
    if cfg.checkpoint.resume and Path(STATE).exists():
        state = utils.load_state(STATE, cfg, loss, optimizer)
        frames, next_ckpt, index, wall_offset = (
            state["frames"],
            state["next_ckpt"],
            state["index"],
            state["wall_s"],
        )
        history = [state["history"]]
        buffer.extend(state["history"])
        traj_offset = int(state["history"]["collector", "traj_ids"].max()) + 1
        resumed = {"resumed_at": frames}
    if frames >= cfg.collector.total_frames:
        logging.getLogger(__name__).warning(
            "%s already holds %d frames (collector.total_frames=%d): nothing to do",
            Path(STATE).resolve(),
            frames,
            cfg.collector.total_frames,
        )
        return
    collector = utils.make_collector(cfg, actor, done_frames=frames)

    start = time.perf_counter() - wall_offset
    bar = tqdm.tqdm(total=cfg.collector.total_frames, initial=frames, desc="SAC", unit="frame")
    for batch in collector:
        batch = batch.reshape(-1)
        if traj_offset:
            batch["collector", "traj_ids"] = batch["collector", "traj_ids"] + traj_offset
        frames += batch.numel()
        bar.update(batch.numel())
        buffer.extend(batch)
        history.append(
            batch.select(
                "observation", "action", "next", ("collector", "traj_ids"), strict=False
            ).clone()
        )
        metrics = {}
        if frames >= cfg.collector.init_random_frames:
            n_updates = int(batch.numel() * cfg.optim.utd_ratio)
            metrics = sac_updates(loss, optimizer, target_update, buffer, n_updates)
        done = batch["next", "done"].squeeze(-1)
        if done.any():
            metrics["train/episode_return"] = batch["next", "episode_reward"][done].mean().item()
        if frames >= next_ckpt or frames >= cfg.collector.total_frames:
            next_ckpt += cfg.checkpoint.every_frames
            history = [torch.cat(history)]
            entry = save_progress(
                cfg,
                actor=actor,
                loss=loss,
                optimizer=optimizer,
                eval_env=eval_env,
                frames=frames,
                next_ckpt=next_ckpt,
                index=index,
                history=history[0],
                start=start,
                extra=resumed,
            )
            resumed = {}
            metrics.update(
                {"eval/return": entry["eval_return"], "eval/normalized": entry["normalized"]}
            )
            bar.set_postfix(eval=f"{entry['eval_return']:.0f}")
        if logger is not None:
            for key, value in metrics.items():
                logger.log_scalar(key, value, step=frames)
        collector.update_policy_weights_()
    bar.close()
    collector.shutdown()


def sac_updates(loss, optimizer, target_update, buffer, n_updates: int) -> dict:
    """``n_updates`` SAC updates (actor, Q-values and temperature in one Adam step each, then the
    target networks); the last update's losses and alpha."""
    for _ in range(n_updates):
        out = loss(buffer.sample())
        total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        target_update.step()
    return {k: v.item() for k, v in out.items() if k.startswith("loss_") or k == "alpha"}


def save_progress(
    cfg, *, actor, loss, optimizer, eval_env, frames, next_ckpt, index, history, start, extra
) -> dict:
    """At a checkpoint: evaluate the actor, save it (``checkpoints/actor_<frames>.pt``, listed in
    ``index.json``), the replay so far (``replay.hdf5``) and the resumable state; the index entry."""
    import utils

    returns = utils.evaluate(eval_env, actor, cfg.checkpoint.eval_episodes)
    mean = sum(returns) / len(returns)
    entry = {
        "frames": frames,
        "eval_return": mean,
        "eval_returns": returns,
        "normalized": normalized_score(cfg.env.name, mean),
        "wall_s": time.perf_counter() - start,  # ``start``: the run's, resumed runs included
        "path": f"checkpoints/actor_{frames:07d}.pt",
        **extra,
    }
    obs_dim = eval_env.observation_spec["observation"].shape[-1]
    save_actor_checkpoint(
        entry["path"],
        actor,
        env_name=cfg.env.name,
        frames=frames,
        eval_return=mean,
        observation_dim=obs_dim,
        action_dim=eval_env.action_spec.shape[-1],
        hidden_sizes=list(cfg.network.hidden_sizes),
    )
    index.append(entry)
    write_index("index.json", index)
    replay = load_offline_dataset(history).transitions
    write_d4rl_hdf5(
        "replay.hdf5",
        d4rl_arrays_from_transitions(replay),
        metadata={"env": cfg.env.name, "frames": frames, "algorithm": "SAC (torchrl)"},
        overwrite=True,
    )
    utils.save_state(
        STATE,
        loss=loss,
        optimizer=optimizer,
        frames=frames,
        next_ckpt=next_ckpt,
        index=index,
        wall_s=entry["wall_s"],
        history=history,
        env_name=cfg.env.name,
        hidden_sizes=list(cfg.network.hidden_sizes),
    )
    return entry


if __name__ == "__main__":
    main()
