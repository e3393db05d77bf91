"""TorchRL offline baselines on DADP's data and evaluation: IQL, CQL, TD3+BC, BC, TorchRL's
diffusion policy, Flow Q-Learning, MPPI and CEM.

    python examples/baselines/offline.py algo=iql                 # task=maze2d-umaze
    python examples/baselines/offline.py algo=diffusion_bc        # DiffusionActor + DiffusionBCLoss
    python examples/baselines/offline.py algo=fql                 # FQLLoss (flow + one-step policy)
    python examples/baselines/offline.py algo=mppi                # or algo=cem
    python examples/baselines/offline.py algo=td3bc task=hopper-medium

The dataset is the DADP example's (same ``data.cache`` file: same generator,
size and seed), the evaluation is the same (:class:`~torchrl_dadp.envs.EvalTask`:
same env, seeded episodes, normalized score). IQL, CQL, TD3+BC, BC, the diffusion policy
(``DiffusionActor`` trained by ``DiffusionBCLoss``) and FQL (``FQLLoss`` over
``FlowMatchingPolicy`` and ``OneStepPolicy``) are TorchRL's loss modules, trained in TorchRL's
``Trainer`` through :func:`~torchrl_dadp.trainers.make_offline_trainer` (single transitions,
target networks by ``SoftUpdate``) with one Adam per network as TorchRL's sota
scripts (TD3+BC: the actor and the targets every second update;
``utils.make_optimizer_groups``; one Adam for all in BC, the diffusion policy and FQL, as their
papers); MPPI and CEM are TorchRL's ``MPPIPlanner`` / ``CEMPlanner`` over the
forward VAE M_f trained here on the same data. Prints one table row and writes
``results.md`` and ``results.json`` in the run folder. ``device=cuda`` trains (and evaluates the
policy) on a GPU, the simulator staying on the CPU; the planners plan on the CPU.
"""

from __future__ import annotations

import sys
from pathlib import Path

APP_DIR = str(Path(__file__).resolve().parent)  # this app's utils.py
EXAMPLES = str(Path(__file__).resolve().parents[1])  # examples/apps.py: what the apps share
sys.path.append(EXAMPLES)
import apps  # noqa: E402

apps.read_deterministic_flag()  # before torch's libraries choose their CPU kernels
apps.register_launchers()  # submitit_local's time limit, before Hydra composes

import json
import logging
import time

import hydra
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_dadp import runtime
from torchrl_dadp.data import normalized_score
from torchrl_dadp.envs import EvalTask, evaluate_policy
from torchrl_dadp.files import write_text_atomic
from torchrl_dadp.loggers import make_stage_logger
from torchrl_dadp.trainers import ResumableStage


@hydra.main(config_path="", config_name="config", version_base="1.3")
def main(cfg):
    """Bad input ends the run with one line naming it and exit status 2 (in a sweep: in the job's
    log, and the sweep goes on)."""
    # a launcher's worker process (submitit) runs main alone
    sys.path[:0] = [folder for folder in (APP_DIR, EXAMPLES) if folder not in sys.path]
    import apps

    apps.run_job(run, cfg, "offline")


def run(cfg):
    import apps
    import utils

    start = time.perf_counter()
    cfg.eval.seed = runtime.eval_seed(cfg.eval.seed, cfg.seed)  # null: 1000 * seed
    utils.check_config(cfg)
    device = apps.start(cfg)
    logger = make_stage_logger(cfg.logger.backend, cfg.logger.exp_name)  # checked before training
    task = EvalTask.from_config(cfg)
    rb = utils.make_replay_buffer(cfg)
    env = task.make_env(cfg.eval.seed)

    def train(
        loss, steps, batch_size, lr, target_updater=None, normalization=None, groups=(None, 1)
    ):
        # resumable: the trainer state in <run folder>/<algo>_trainer, checked against the settings
        stage = ResumableStage(
            Path("."),
            cfg.algo.name,
            settings=utils.trainer_settings(cfg, rb),
            log=logging.getLogger("offline"),
        )
        stage.announce()
        stage.train(
            loss.to(device),
            rb,
            device=device,
            batch_size=batch_size,
            horizon=None,
            steps=steps,
            lr=lr,
            normalization=normalization,
            target_updater=target_updater,
            optimizer_groups=groups[0],
            target_every=groups[1],
            logger=logger,
            log_interval=cfg.logger.log_interval,
            save_interval=cfg.checkpoint_interval,
        )

    if cfg.algo.name in utils.PLANNERS:
        policy = utils.make_mppi(
            cfg,
            rb,
            lambda loss, normalization: train(
                loss,
                cfg.algo.vae_steps,
                cfg.algo.vae_batch_size,
                cfg.algo.vae_lr,
                normalization=normalization,
            ),
            env,
        )
    else:
        obs_dim = rb.transitions["observation"].shape[-1]
        loss, policy, target_updater = utils.make_loss(cfg, obs_dim, env.action_spec, device)
        groups = utils.make_optimizer_groups(cfg, loss)
        train(
            loss, cfg.optim.steps, cfg.optim.batch_size, cfg.optim.lr, target_updater, groups=groups
        )

    if device.type != "cpu" and cfg.algo.name not in utils.PLANNERS:
        env = env.to(device)  # the simulator stays on the CPU; TorchRL moves its tensors
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        summary, _ = evaluate_policy(
            env,
            policy,
            num_episodes=cfg.eval.episodes,
            max_steps=task.max_steps,
            score_name=task.score_name,
            seed=cfg.eval.seed,
        )
    env.close()
    d4rl = normalized_score(task.d4rl_score_name, summary["return_mean"])
    if logger is not None:
        logger.log_scalar("evaluation/score", summary["score_mean"], step=0)
    row = (
        f"| {cfg.algo.name} | {summary['score_mean']:.1f} ± {summary['score_se']:.1f} | "
        f"{d4rl:.1f} | {summary['episodes']} |"
    )
    header = f"| algorithm | score ({task.score_name}) mean ± s.e. | D4RL-constant score | episodes |\n|---|---|---|---|"
    print(header + "\n" + row)
    write_text_atomic("results.md", header + "\n" + row + "\n")
    record = {"algo": cfg.algo.name, "score_name": task.score_name, "d4rl_score": d4rl, **summary}
    record["machine"] = runtime.machine_record()
    record["wall_clock_s"] = time.perf_counter() - start  # this process: a resumed run's last part
    write_text_atomic("results.json", json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
