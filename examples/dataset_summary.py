"""Quickstart: collect a few TorchRL rollouts, store them as D4RL HDF5, load them back, summarise.

    python examples/dataset_summary.py [--env Hopper-v5] [--steps 5000] [--out outputs/quickstart]

It walks through the offline-data layer: a random-policy rollout (TorchRL
``GymEnv.rollout``) → ``load_offline_dataset`` (TED transitions) → a D4RL-format
file → the same buffer re-loaded from the file → ``[batch, horizon]`` trajectory
windows with normalizers and return targets.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from torchrl.envs import GymEnv

from torchrl_dadp.data import (
    d4rl_arrays_from_transitions,
    fit_normalizers,
    load_offline_dataset,
    normalized_score,
    write_d4rl_hdf5,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--horizon", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/quickstart")
    args = parser.parse_args()
    torch.manual_seed(args.seed)

    env = GymEnv(args.env)
    env.set_seed(args.seed)
    start = time.perf_counter()
    rollout = env.rollout(args.steps, break_when_any_done=False)  # random actions, auto-reset
    env.close()
    print(f"collected {rollout.shape[0]:,} {args.env} steps in {time.perf_counter() - start:.1f} s")

    from_rollout = load_offline_dataset(rollout)
    path = Path(args.out) / f"{args.env.lower()}-random.hdf5"
    write_d4rl_hdf5(
        path,
        d4rl_arrays_from_transitions(from_rollout.transitions),
        metadata={"env": args.env, "policy": "uniform random", "seed": args.seed},
        overwrite=True,
    )
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)\n")

    rb = load_offline_dataset(path, horizon=args.horizon, batch_size=64, pad=True, discount=0.99)
    same = all(
        torch.equal(rb.transitions[k], from_rollout.transitions[k])
        for k in ("observation", "action", ("next", "observation"), ("next", "reward"), "episode")
    )
    print(rb.summary())
    print(f"file round trip identical to the rollout buffer: {same}")

    norms = fit_normalizers(rb.transitions, {"observation": "gaussian", "action": "gaussian"})
    rb.append_transform(norms)
    batch = rb.sample()
    valid = batch["collector", "mask"]
    print(
        f"\nwindow batch {list(batch.shape)}: observation {list(batch['observation'].shape)}, "
        f"{100 * valid.float().mean():.1f}% valid steps, "
        f"normalized observation mean {batch['observation'][valid].mean():+.3f} "
        f"std {batch['observation'][valid].std():.3f}"
    )
    returns = (
        rb.transitions["next", "reward"]
        .squeeze(-1)
        .new_zeros(rb.metadata["episodes"])
        .index_add_(0, rb.transitions["episode"], rb.transitions["next", "reward"].squeeze(-1))
    )
    name = args.env.split("-")[0].lower()
    print(
        f"episode return {returns.mean():.1f} ± {returns.std() / returns.numel() ** 0.5:.1f} "
        f"(D4RL-normalized {normalized_score(name, returns.mean().item()):.2f})"
    )
    if not same:
        raise SystemExit("the D4RL round trip changed the data")


if __name__ == "__main__":
    main()
