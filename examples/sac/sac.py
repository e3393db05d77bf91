"""SAC on a Gymnasium MuJoCo env with TorchRL's SACLoss, Collector, replay buffer and SoftUpdate.

    python examples/sac/sac.py env.name=Hopper-v5 collector.total_frames=300000

Every ``checkpoint.every_frames`` frames it evaluates the stochastic policy,
saves ``checkpoints/actor_<frames>.pt`` and ``index.json`` (frames, returns),
and rewrites ``replay.hdf5`` (D4RL format: every transition collected so far,
in order): the inputs of the ``medium`` / ``medium-replay`` / ``medium-expert``
generators (``python -m torchrl_dadp.data.generate locomotion ...``).
"""

from __future__ import annotations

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
    collector = utils.make_collector(cfg, actor)
    buffer = utils.make_replay_buffer(cfg)

    ckpt_dir = Path("checkpoints")
    ckpt_dir.mkdir(exist_ok=True)
    index: list[dict] = []
    history = []
    obs_dim = eval_env.observation_spec["observation"].shape[-1]
    act_dim = eval_env.action_spec.shape[-1]

    frames = 0
    next_ckpt = cfg.checkpoint.every_frames
    start = time.perf_counter()
    bar = tqdm.tqdm(total=cfg.collector.total_frames, desc="SAC", unit="frame")
    for batch in collector:
        batch = batch.reshape(-1)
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
            for _ in range(n_updates):
                sample = buffer.sample()
                out = loss(sample)
                total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
                optimizer.zero_grad()
                total.backward()
                optimizer.step()
                target_update.step()
            metrics = {k: v.item() for k, v in out.items() if k.startswith("loss_") or k == "alpha"}
        done = batch["next", "done"].squeeze(-1)
        if done.any():
            metrics["train/episode_return"] = batch["next", "episode_reward"][done].mean().item()
        if frames >= next_ckpt or frames >= cfg.collector.total_frames:
            next_ckpt += cfg.checkpoint.every_frames
            returns = utils.evaluate(eval_env, actor, cfg.checkpoint.eval_episodes)
            mean = sum(returns) / len(returns)
            entry = {
                "frames": frames,
                "eval_return": mean,
                "eval_returns": returns,
                "normalized": normalized_score(cfg.env.name, mean),
                "wall_s": time.perf_counter() - start,
                "path": f"checkpoints/actor_{frames:07d}.pt",
            }
            save_actor_checkpoint(
                entry["path"],
                actor,
                env_name=cfg.env.name,
                frames=frames,
                eval_return=mean,
                observation_dim=obs_dim,
                action_dim=act_dim,
                hidden_sizes=list(cfg.network.hidden_sizes),
            )
            index.append(entry)
            write_index("index.json", index)
            replay = load_offline_dataset(torch.cat(history)).transitions
            write_d4rl_hdf5(
                "replay.hdf5",
                d4rl_arrays_from_transitions(replay),
                metadata={"env": cfg.env.name, "frames": frames, "algorithm": "SAC (torchrl)"},
                overwrite=True,
            )
            metrics.update({"eval/return": mean, "eval/normalized": entry["normalized"]})
            bar.set_postfix(eval=f"{mean:.0f}")
        if logger is not None:
            for key, value in metrics.items():
                logger.log_scalar(key, value, step=frames)
        collector.update_policy_weights_()
    bar.close()
    collector.shutdown()


if __name__ == "__main__":
    main()
