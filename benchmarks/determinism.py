"""Which settings make the U-Net's training give the same bits under other CPU kernels.

    python benchmarks/determinism.py [--steps 20] [--horizon 64] [--repeats 3]

Each case is a fresh process (the kernel choices are made once per process) that trains the main
job's U-Net (Maze2D dims: 4 + 2, width 16, levels (1, 4, 8), N 32, τ^0 predicted) for ``--steps``
updates of batch 16 on fixed random windows from seed 0, then plans one batch of 4 (no grad), and
an MLP of the VAEs' size (no convolution) for as many Adam steps, and prints the SHA-256 of the
U-Net's weights, of its plans and of the MLP's weights, and the U-Net's training updates/s. The cases ask
this host for the kernels another host of the same CPU name would choose (the instruction sets
of oneDNN (``ONEDNN_MAX_CPU_ISA``), ATen's vectorized kernels (``ATEN_CPU_CAPABILITY``) and MKL
(``MKL_ENABLE_INSTRUCTIONS``)), in the library's two modes:

* ``default``: the stack as installed;
* ``deterministic``: ``TORCHRL_DADP_DETERMINISTIC=1`` (the kernels pinned when ``torchrl_dadp``
  is imported), verified by :func:`torchrl_dadp.runtime.deterministic`.

A mode is host-independent when every case of it prints one digest; a 1-thread case is printed
apart (the thread count is a setting of the run in both modes). Updates/s are medians over
``--repeats`` runs of this host's case, interleaved, so the cost of the mode is a ratio within
one run.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import os
import statistics
import subprocess
import sys
import time

# (label, environment): kernels another host of the same name would choose. A host can only be
# asked for less than it has, so the cases step down from this one's best: on an AVX-512 host
# "AVX2" is another CPU generation, on an AVX2 host the SSE cases are
HOSTS = {
    "this host": {},
    "oneDNN AVX2": {"ONEDNN_MAX_CPU_ISA": "AVX2"},
    "oneDNN SSE4.1": {"ONEDNN_MAX_CPU_ISA": "SSE41"},
    "ATen DEFAULT": {"ATEN_CPU_CAPABILITY": "default"},
    "MKL SSE4.2": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
    "all lower": {
        "ONEDNN_MAX_CPU_ISA": "SSE41",
        "ATEN_CPU_CAPABILITY": "default",
        "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
    },
}
KERNEL_VARIABLES = (
    "ONEDNN_MAX_CPU_ISA",
    "ATEN_CPU_CAPABILITY",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_CBWR",
)
MODES = ("default", "deterministic")


def worker(mode: str, steps: int, horizon: int) -> dict:
    """Train and plan in this process; the digests and the training speed."""
    threads = int(os.environ.get("DETERMINISM_THREADS", "2"))
    importlib.import_module("torchrl_dadp")  # first: it pins the kernels in deterministic mode
    import torch
    from tensordict import TensorDict

    from torchrl_dadp.modules import TemporalUnet, TrajectoryDiffusion, TransitionLayout
    from torchrl_dadp.objectives import DiffusionLoss
    from torchrl_dadp.runtime import deterministic, kernel_record
    from torchrl_dadp.trainers import make_adam

    if mode == "deterministic":
        deterministic()  # TORCHRL_DADP_DETERMINISTIC=1 pinned the kernels at import: verified here
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    layout = TransitionLayout(4, 2)
    net = TemporalUnet(6, dim=16, dim_mults=(1, 4, 8))
    model = TrajectoryDiffusion(
        net, layout, num_steps=32, prediction_type="sample", clip_denoised=True
    )
    loss = DiffusionLoss(model, action_weight=1.0)
    opt = make_adam(loss.parameters(), lr=2e-4)
    gen = torch.Generator().manual_seed(1)
    batches = [
        TensorDict(
            {
                "observation": torch.randn(16, horizon, 4, generator=gen).clamp(-1, 1),
                "action": torch.randn(16, horizon, 2, generator=gen).clamp(-1, 1),
            },
            [16, horizon],
        )
        for _ in range(4)
    ]
    model.train()
    start = time.perf_counter()
    for step in range(steps):
        out = loss(batches[step % len(batches)])
        opt.zero_grad()
        out["loss_diffusion"].backward()
        opt.step()
    elapsed = time.perf_counter() - start
    # an MLP of the VAEs' and the baselines' size, trained alike: Linear layers, no convolution
    torch.manual_seed(0)
    mlp = torch.nn.Sequential(
        torch.nn.Linear(6, 256),
        torch.nn.Mish(),
        torch.nn.Linear(256, 256),
        torch.nn.Mish(),
        torch.nn.Linear(256, 4),
    )
    mlp_opt = make_adam(mlp.parameters(), lr=1e-3)
    inputs, targets = torch.randn(64, 6, generator=gen), torch.randn(64, 4, generator=gen)
    for _ in range(steps):
        mlp_loss = (mlp(inputs) - targets).pow(2).mean()
        mlp_opt.zero_grad()
        mlp_loss.backward()
        mlp_opt.step()
    mlp_digest = hashlib.sha256()
    for value in mlp.state_dict().values():
        mlp_digest.update(value.detach().contiguous().numpy().tobytes())
    model.eval()
    weights = hashlib.sha256()
    for name, value in sorted(model.state_dict().items()):
        weights.update(name.encode())
        weights.update(value.detach().contiguous().numpy().tobytes())
    torch.manual_seed(2)
    with torch.no_grad():
        plans = model.sample(horizon=horizon, observation=torch.zeros(4, 4)).trajectory
    record = kernel_record()
    return {
        "weights": weights.hexdigest()[:16],
        "mlp": mlp_digest.hexdigest()[:16],
        "plans": hashlib.sha256(plans.contiguous().numpy().tobytes()).hexdigest()[:16],
        "updates_per_s": steps / elapsed,
        "threads": torch.get_num_threads(),
        "kernels": f"{record['aten']}/{record['onednn']}/MKL {record['mkl']}",
    }


def run_case(mode: str, host: dict, args) -> dict:
    env = {key: value for key, value in os.environ.items() if key not in KERNEL_VARIABLES}
    env.update(host)  # "this host" is the stack's own choice, not the caller's
    env["TORCHRL_DADP_DETERMINISTIC"] = "1" if mode == "deterministic" else "0"
    cmd = [sys.executable, __file__, "--worker", mode, "--steps", str(args.steps)]
    cmd += ["--horizon", str(args.horizon)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(f"{mode} / {host}: exit {out.returncode}\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--horizon", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--worker", choices=MODES)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.steps, args.horizon)))
        return
    speed = {mode: [] for mode in MODES}
    for mode in MODES:
        digests = {}
        for label, host in HOSTS.items():
            result = run_case(mode, host, args)
            digests[label] = result
            print(
                f"{mode:<14} {label:<14} U-Net {result['weights']}  plans {result['plans']}  "
                f"MLP {result['mlp']}  "
                f"{result['updates_per_s']:6.2f} updates/s  threads {result['threads']}  "
                f"kernels {result['kernels']}",
                flush=True,
            )
        same = len({(r["weights"], r["plans"]) for r in digests.values()}) == 1
        mlp_same = len({r["mlp"] for r in digests.values()}) == 1
        print(
            f"{mode}: U-Net {'one digest on every case' if same else 'digests differ'}; "
            f"MLP {'one digest on every case' if mlp_same else 'digests differ'}"
        )
        # the thread count is a setting of the run, not of the host: it changes the bits in
        # either mode (a leaked thread was the bug; runtime.set_threads keeps the count)
        other = run_case(mode, {"DETERMINISM_THREADS": "1"}, args)
        print(
            f"{mode:<14} {'1 thread':<14} U-Net {other['weights']}  plans {other['plans']}  "
            f"MLP {other['mlp']}  "
            f"{other['updates_per_s']:6.2f} updates/s  threads {other['threads']}",
            flush=True,
        )
    for _ in range(args.repeats):  # interleaved: machine noise hits both modes alike
        for mode in MODES:
            speed[mode].append(run_case(mode, {}, args)["updates_per_s"])
    default, det = (statistics.median(speed[m]) for m in MODES)
    print(
        f"updates/s (median of {args.repeats}, this host, 2 threads): default {default:.2f}, "
        f"deterministic {det:.2f} (x{det / default:.2f})"
    )


if __name__ == "__main__":
    main()
