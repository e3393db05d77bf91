"""Train the forward (M_f) and inverse (M_i) dynamics VAEs and report held-out MSE beside Table 4.

    python examples/dynamics/train_dynamics.py data.maze=umaze optim.steps=20000
    python examples/dynamics/train_dynamics.py data.task=hopper-medium data.steps=1000000

The VAEs train as the DADP app trains them (:func:`~torchrl_dadp.trainers.train_dynamics_vae`:
TorchRL's Trainer on i.i.d. transitions of the first 90 % of the dataset, held-out MSE on the last
10 % every ``dynamics.validation_interval`` updates, the best weights kept), in the app's
normalized space: the normalization fitted on the whole dataset, min-max (``limits``) for the mazes
and Gaussian for MuJoCo, as the app's task configs set them (``data.normalizer``). Each is saved
as a checkpoint (``forward.pt``, ``inverse.pt``) with its normalization; the table (normalized and
raw units, with the copy-the-state / mean-action baselines and the paper's value) is printed and
written to ``table4.md``.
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

import hydra

from torchrl_dadp.checkpoints import save_dynamics_checkpoint
from torchrl_dadp.files import atomic_path
from torchrl_dadp.loggers import make_stage_logger
from torchrl_dadp.trainers import split_transitions, train_dynamics_vae

PAPER_TABLE4 = {  # (forward, inverse) held-out MSE, paper Table 4
    "halfcheetah-medium-expert": (0.8538, 0.0086),
    "halfcheetah-medium": (0.9465, 0.0089),
    "halfcheetah-medium-replay": (1.1733, 0.0148),
    "hopper-medium-expert": (0.0360, 0.0320),
    "hopper-medium": (0.0373, 0.0254),
    "hopper-medium-replay": (0.0762, 0.0486),
    "walker2d-medium-expert": (0.3338, 0.0322),
    "walker2d-medium": (0.3498, 0.0320),
    "walker2d-medium-replay": (0.8267, 0.0879),
    "maze2d-umaze": (0.0014, 0.0183),
    "maze2d-medium": (0.0022, 0.0150),
    "maze2d-large": (0.0016, 0.0204),
}


@hydra.main(config_path="", config_name="config", version_base="1.3")
def main(cfg):
    """Bad input ends the run with one line naming it and exit status 2 (in a sweep: in the job's
    log, and the sweep goes on)."""
    # a launcher's worker process (submitit) runs main alone
    sys.path[:0] = [folder for folder in (APP_DIR, EXAMPLES) if folder not in sys.path]
    import apps

    apps.run_job(run, cfg, "train_dynamics")


def run(cfg):
    import apps
    import utils

    utils.check_config(cfg)  # the whole config (the logger too) before the dataset
    apps.start(cfg)
    data = utils.make_dataset(cfg)
    normalization = utils.make_normalization(cfg, data)
    train, test = split_transitions(data, cfg.data.test_fraction)
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    rows = []
    for k, kind in enumerate(("forward", "inverse")):
        vae = utils.make_vae(cfg, kind, obs_dim, act_dim)
        report = train_dynamics_vae(
            utils.make_loss(cfg, vae),
            train,
            test,
            normalization,
            batch_size=cfg.optim.batch_size,
            steps=cfg.optim.steps,
            lr=cfg.optim.lr,
            validation_interval=cfg.dynamics.validation_interval,
            logger=make_stage_logger(cfg.logger.backend, f"{cfg.logger.exp_name}_{kind}"),
            log_interval=cfg.logger.log_interval,
            progress_desc=f"{kind} VAE",
        )
        save_dynamics_checkpoint(
            f"{kind}.pt",
            vae,
            normalization=normalization,
            extra={"held_out": report, "steps": cfg.optim.steps},
        )
        paper = (
            PAPER_TABLE4.get(cfg.data.task, (float("nan"),) * 2)[k]
            if cfg.data.source is None
            else float("nan")
        )
        rows.append((kind, report, paper))

    lines = [
        "| model | test MSE (normalized) | test MSE (raw) | baseline | baseline MSE (raw) "
        "| best update | paper Table 4 |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, r, paper in rows:
        lines.append(
            f"| {kind} | {r['mse_normalized']:.5f} | {r['mse_raw']:.5f} | {r['baseline']} | "
            f"{r['baseline_mse_raw']:.5f} | {r['best_step']} | {paper:.4f} |"
        )
    table = "\n".join(lines)
    print(table)
    with atomic_path("table4.md", overwrite=True) as tmp:
        tmp.write_text(table + "\n")


if __name__ == "__main__":
    main()
