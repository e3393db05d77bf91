"""Train the DADP diffusion model with PyTorch DDP (one process per GPU, or CPU processes with gloo).

    torchrun --nproc_per_node 2 examples/ddp/train_diffusion_ddp.py --steps 2000 --out diffusion.pt
    torchrun --nproc_per_node 4 examples/ddp/train_diffusion_ddp.py --source d4rl:maze2d-large-v1 ...

Every process loads the dataset, builds the same model (DDP broadcasts rank 0's weights), samples
its own windows (seed + rank) and averages gradients with the others through
``make_offline_trainer(..., ddp=True)``: the effective batch is ``world_size * --batch-size``.
Rank 0 writes the diffusion checkpoint (EMA weights, normalization) that ``examples/dadp/dadp.py``
uses as its ``checkpoints/diffusion.pt``. Backend: NCCL on CUDA, gloo on CPU.

Resumable: every ``--save-interval`` updates rank 0 writes the trainer state (``--state``: weights,
EMA, optimizer, every rank's RNG streams); the same command started again (after a kill, a
preemption, or by ``torchrun --max-restarts``) resumes there and ends with the weights of a run
never interrupted. The state stays beside ``--out`` when training ends (delete it to start over).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch
import torch.distributed as dist
from torchrl.objectives import SoftUpdate

from torchrl_dadp._checks import check_value
from torchrl_dadp.checkpoints import save_diffusion_checkpoint
from torchrl_dadp.data import fit_normalizers, load_offline_dataset
from torchrl_dadp.data.generate import cached_dataset, check_source
from torchrl_dadp.envs import MAZES
from torchrl_dadp.modules import TemporalUnet, TrajectoryDiffusion, TransitionLayout
from torchrl_dadp.objectives import DiffusionLoss
from torchrl_dadp.trainers import make_offline_trainer

# every numeric flag and its rule (torchrl_dadp._checks.RULES, the table the apps share)
RULES = {
    "data_steps": "count",
    "horizon": "count",
    "dim": "count",
    "num_steps": "count",
    "steps": "count",
    "batch_size": "count",
    "lr": "positive",
    "seed": "seed",
    "threads": "count",
    "save_interval": "count",
}


def check_args(args) -> None:
    """Every flag before any work: one error naming the first bad one."""
    for name, rule in RULES.items():
        check_value("--" + name.replace("_", "-"), getattr(args, name), rule)
    for mult in args.dim_mults:
        check_value("--dim-mults", mult, "count")
    if args.horizon % 2 ** (len(args.dim_mults) - 1):
        raise ValueError(
            f"--horizon={args.horizon}: expected a multiple of {2 ** (len(args.dim_mults) - 1)} "
            f"(the U-Net halves it for --dim-mults {args.dim_mults})"
        )
    if args.maze not in MAZES:  # its goal segments the windows, --source or not
        raise ValueError(f"--maze={args.maze!r}: expected one of {sorted(MAZES)}")
    check_source(args.source, ".")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maze", default="umaze", help="generated Maze2D data when no --source")
    parser.add_argument("--source", default=None, help="any load_offline_dataset source")
    parser.add_argument("--data-steps", type=int, default=200_000)
    parser.add_argument("--cache", default="datasets")
    parser.add_argument("--horizon", type=int, default=128)
    parser.add_argument("--dim", type=int, default=32)
    parser.add_argument("--dim-mults", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--num-steps", type=int, default=32, help="diffusion steps N")
    parser.add_argument("--steps", type=int, default=2000, help="updates")
    parser.add_argument("--batch-size", type=int, default=32, help="windows per process")
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="diffusion.pt")
    parser.add_argument(
        "--state", default=None, help="trainer state (default: diffusion_trainer beside --out)"
    )
    parser.add_argument("--save-interval", type=int, default=500, help="updates between states")
    parser.add_argument(
        "--save-every-rank", action="store_true", help="also write <out>.rank<k> (sync checks)"
    )
    args = parser.parse_args()
    try:
        check_args(args)
    except (ValueError, FileNotFoundError) as err:
        parser.error(str(err))  # one line, exit status 2, before any process group

    cuda = torch.cuda.is_available()
    dist.init_process_group("nccl" if cuda else "gloo")
    rank = dist.get_rank()
    if cuda:
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", 0)))
    torch.set_num_threads(args.threads)
    if rank == 0 and args.source is None:  # generate once, the others wait
        cached_dataset("maze2d", args.maze, cache=args.cache, steps=args.data_steps, seed=args.seed)
    dist.barrier()
    source = args.source or cached_dataset(
        "maze2d", args.maze, cache=args.cache, steps=args.data_steps, seed=args.seed
    )
    rb = load_offline_dataset(source, horizon=args.horizon, maze2d_goal=MAZES[args.maze].eval_goal)
    data = rb.transitions
    norms = fit_normalizers(data, {"observation": "limits", "action": "limits"})
    layout = TransitionLayout(data["observation"].shape[-1], data["action"].shape[-1])
    torch.manual_seed(args.seed)  # same initial weights everywhere
    device = torch.device("cuda") if cuda else torch.device("cpu")
    model = TrajectoryDiffusion(
        TemporalUnet(layout.transition_dim, dim=args.dim, dim_mults=tuple(args.dim_mults)),
        layout,
        num_steps=args.num_steps,
        prediction_type="sample",
        clip_denoised=True,
    ).to(device)
    loss = DiffusionLoss(model)
    ema = SoftUpdate(loss, eps=0.995)
    torch.manual_seed(args.seed + 1000 * (rank + 1))  # each rank its own windows
    state = Path(args.state or Path(args.out).with_name("diffusion_trainer"))
    resuming = state.exists()
    trainer = make_offline_trainer(
        loss,
        rb,
        batch_size=args.batch_size,
        horizon=args.horizon,
        steps=args.steps,
        lr=args.lr,
        normalization=norms,
        target_updater=ema,
        ddp=True,
        save_file=state,
        save_interval=args.save_interval,
        settings={"data_steps": args.data_steps, "seed": args.seed, "maze": args.maze},
    )
    if rank == 0:
        done = f"resuming from {state} after {trainer.collected_frames} of {args.steps} updates"
        print(done if resuming else f"training from update 0 ({state})")
    trainer.train()
    ema_state = loss.ema_state_dict()
    if rank == 0:
        save_diffusion_checkpoint(args.out, model.cpu(), ema_state=ema_state, normalization=norms)
    if args.save_every_rank:
        torch.save({"model": model.cpu().state_dict(), "ema": ema_state}, f"{args.out}.rank{rank}")
    dist.barrier()
    dist.destroy_process_group()


if __name__ == "__main__":
    main()
