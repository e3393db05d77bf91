"""Data-layer benchmark: load a 1M-transition D4RL-format file, build and sample windows.

    python benchmarks/bench_data.py [--steps 1000000] [--repeats 3]

Prints the median of ``--repeats`` loads (file → TED buffer → window sampler
ready, first batch drawn) and of 200 window batches of 64 × 32, next to the
targets (15 s and 5 ms). The file has Hopper dimensions (11 / 3), gzip
compression as D4RL's, episodes of up to 1000 steps.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from torchrl_dadp.data import load_offline_dataset, write_d4rl_hdf5


def make_file(path: Path, steps: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    lengths = rng.integers(50, 1001, size=steps // 50 + 1)
    ends = np.cumsum(lengths)
    ends = ends[ends < steps]
    terminals = np.zeros(steps, dtype=bool)
    timeouts = np.zeros(steps, dtype=bool)
    terminals[ends[lengths[: len(ends)] < 1000] - 1] = True
    timeouts[ends[lengths[: len(ends)] == 1000] - 1] = True
    obs = rng.standard_normal((steps + 1, 11), dtype=np.float32)
    write_d4rl_hdf5(
        path,
        {
            "observations": obs[:-1],
            "next_observations": obs[1:],
            "actions": rng.uniform(-1, 1, (steps, 3)).astype(np.float32),
            "rewards": rng.standard_normal(steps, dtype=np.float32),
            "terminals": terminals,
            "timeouts": timeouts,
        },
        overwrite=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.hdf5"
        t0 = time.perf_counter()
        make_file(path, args.steps)
        print(
            f"wrote {args.steps:,} transitions ({path.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s"
        )

        load_times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            rb = load_offline_dataset(path, horizon=32, batch_size=64)
            rb.sample()  # the sampler indexes the episodes on its first call
            load_times.append(time.perf_counter() - t0)
        sample_times = []
        for _ in range(200):
            t0 = time.perf_counter()
            batch = rb.sample()
            sample_times.append(time.perf_counter() - t0)
        assert batch.shape == torch.Size([64, 32])

    load = statistics.median(load_times)
    sample = statistics.median(sample_times) * 1e3
    print(f"episodes {rb.metadata['episodes']:,}, windows {rb.metadata['windows']['windows']:,}")
    print(f"load + window sampler   {load:6.2f} s   (target 15 s; ratio to target {load / 15:.2f})")
    print(
        f"sample 64x32 windows    {sample:6.2f} ms  (target 5 ms; ratio to target {sample / 5:.2f})"
    )


if __name__ == "__main__":
    main()
