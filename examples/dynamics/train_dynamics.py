"""Train the forward (M_f) and inverse (M_i) dynamics VAEs and report held-out MSE beside Table 4.

    python examples/dynamics/train_dynamics.py data.maze=umaze optim.steps=20000
    python examples/dynamics/train_dynamics.py data.task=hopper-medium data.steps=1000000

Both VAEs train on Gaussian-normalized transitions (the diffusion model's space),
on the first 90 % of the dataset; the last 10 % is the held-out test set. Each
is saved as a checkpoint (``forward.pt``, ``inverse.pt``) with its normalizers;
the table (normalized and raw units, with the copy-the-state / mean-action
baselines and the paper's value) is printed and written to ``table4.md``.
"""

from __future__ import annotations

import hydra
import torch
import tqdm

from torchrl_dadp.checkpoints import save_dynamics_checkpoint
from torchrl_dadp.loggers import make_stage_logger
from torchrl_dadp.objectives import dynamics_test_mse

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
    import utils

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    logger = make_stage_logger(cfg.logger.backend, cfg.logger.exp_name)
    data = utils.make_dataset(cfg)
    train, test = utils.split(data, cfg.data.test_fraction)
    obs_norm, act_norm = utils.make_normalizers(train)
    train_n = utils.normalized(train, obs_norm, act_norm)
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]

    rows = []
    for k, kind in enumerate(("forward", "inverse")):
        vae = utils.make_vae(cfg, kind, obs_dim, act_dim)
        loss = utils.make_loss(cfg, vae)
        optimizer = utils.make_optimizer(cfg, loss)
        for step in tqdm.trange(cfg.optim.steps, desc=f"{kind} VAE"):
            idx = torch.randint(0, train_n.shape[0], (cfg.optim.batch_size,))
            out = loss(train_n[idx])
            total = out["loss_reconstruction"] + out["loss_kl"] + out["loss_mse"]
            optimizer.zero_grad()
            total.backward()
            optimizer.step()
            if logger is not None and step % 100 == 0:
                for key in ("loss_reconstruction", "loss_kl", "loss_mse"):
                    logger.log_scalar(f"{kind}/{key}", out[key].item(), step=step)
        report = dynamics_test_mse(
            vae,
            test["observation"],
            test["action"],
            test["next", "observation"],
            observation_normalizer=obs_norm,
            action_normalizer=act_norm,
        )
        save_dynamics_checkpoint(
            f"{kind}.pt",
            vae,
            normalizers={"observation": obs_norm, "action": act_norm},
            extra={"test_mse": report, "steps": cfg.optim.steps},
        )
        paper = (
            PAPER_TABLE4.get(cfg.data.task, (float("nan"),) * 2)[k]
            if cfg.data.source is None
            else float("nan")
        )
        rows.append((kind, report, paper))

    lines = [
        "| model | test MSE (normalized) | test MSE (raw) | baseline | baseline MSE (raw) | paper Table 4 |",
        "|---|---|---|---|---|---|",
    ]
    for kind, r, paper in rows:
        lines.append(
            f"| {kind} | {r['mse_normalized']:.5f} | {r['mse_raw']:.5f} | {r['baseline']} | "
            f"{r['baseline_mse_raw']:.5f} | {paper:.4f} |"
        )
    table = "\n".join(lines)
    print(table)
    with open("table4.md", "w") as f:
        f.write(table + "\n")


if __name__ == "__main__":
    main()
