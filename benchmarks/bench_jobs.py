"""Two jobs at one thread each against one job at two threads (sota-check's ``JOBS=2`` / ``JOBS=1``).

    python benchmarks/bench_jobs.py [--repeats 3] [--seconds 20]

The sota-check scripts run their task chains either one after the other at the apps' two threads
(``JOBS=1``) or two side by side at one thread each (``JOBS=2``). This measures which gets more
work out of the machine, for the two things a locomotion chain spends its time on (Hopper dims,
TemporalUnet(dim=32, dim_mults=(1, 2, 4, 8)), horizon 32, 20 diffusion steps; untrained weights):

* ``train``: one diffusion update (DiffusionLoss forward + backward + Adam + EMA, batch 32, the cpu
  preset's single-batch update);
* ``plan``: one evaluation step of table3_mini.sh's planner (DADP-F guidance, 3-step DDIM, 4
  J-ranked candidates) for 10 episodes at once.

Each repeat runs, for each workload, one process at two threads, then two processes at one thread
each started together (a barrier), every process doing as many calls as it can in ``--seconds``
after a warm-up. Printed: calls per second of the machine in both conditions (medians over the
repeats) and their ratio ``2 jobs / 1 job`` (above 1: ``JOBS=2`` is faster).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

WORKLOADS = ("train", "plan")


def make_call(workload: str):
    import torch
    from tensordict import TensorDict
    from torchrl.objectives import SoftUpdate

    from torchrl_dadp.modules import (
        DADPPlanner,
        DynamicsEnergy,
        ForwardDynamicsVAE,
        ReturnPredictor,
        TemporalUnet,
        TrajectoryDiffusion,
        TransitionLayout,
        make_guide,
    )
    from torchrl_dadp.objectives import DiffusionLoss
    from torchrl_dadp.trainers import make_adam

    torch.manual_seed(0)
    layout = TransitionLayout(11, 3)
    model = TrajectoryDiffusion(
        TemporalUnet(14, dim_mults=(1, 2, 4, 8)), layout, num_steps=20, prediction_type="sample"
    )
    if workload == "train":
        batch = TensorDict(
            {"observation": torch.randn(32, 32, 11), "action": torch.randn(32, 32, 3)}, [32, 32]
        )
        loss = DiffusionLoss(model, action_weight=10.0)
        ema = SoftUpdate(loss, eps=0.995)
        opt = make_adam(loss.parameters(), lr=2e-4)

        def call():
            out = loss(batch)
            opt.zero_grad()
            out["loss_diffusion"].backward()
            opt.step()
            ema.step()

        return call
    J = ReturnPredictor(14, 32).eval()
    guide, pre = make_guide(
        "dadp-f",
        return_predictor=J,
        forward_energy=DynamicsEnergy(ForwardDynamicsVAE(11, 3), layout),
        lam=0.9,
        beta=0.1,
    )
    planner = DADPPlanner(
        model.eval(),
        horizon=32,
        guide=guide,
        pre_guide=pre,
        return_predictor=J,
        num_candidates=4,
        sampler="ddim",
        num_sample_steps=3,
    )
    obs = torch.randn(10, 11)
    return lambda: planner.proposal(obs, None)


def worker(workload: str, threads: int, seconds: float, barrier, results) -> None:
    import torch

    torch.set_num_threads(threads)
    call = make_call(workload)
    for _ in range(3):  # warm-up
        call()
    barrier.wait()
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        call()
        calls += 1
    results.put(calls / (time.perf_counter() - t0))


def machine_rate(workload: str, jobs: int, seconds: float) -> float:
    """Calls per second of all ``jobs`` processes together (``2 // jobs`` threads each)."""
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(jobs), ctx.Queue()
    procs = [
        ctx.Process(target=worker, args=(workload, 2 // jobs, seconds, barrier, results))
        for _ in range(jobs)
    ]
    for p in procs:
        p.start()
    rates = [results.get() for _ in procs]
    for p in procs:
        p.join()
        if p.exitcode:
            raise SystemExit(f"a {workload} worker failed (exit code {p.exitcode})")
    return sum(rates)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    rates = {(w, j): [] for w in WORKLOADS for j in (1, 2)}
    for repeat in range(args.repeats):
        for workload in WORKLOADS:
            for jobs in (1, 2):
                rates[workload, jobs].append(machine_rate(workload, jobs, args.seconds))
                print(f"repeat {repeat} {workload} jobs={jobs}: {rates[workload, jobs][-1]:.2f}/s")
    for workload in WORKLOADS:
        one, two = (statistics.median(rates[workload, j]) for j in (1, 2))
        print(
            f"{workload:<5} 1 job x 2 threads {one:6.2f}/s   2 jobs x 1 thread {two:6.2f}/s   "
            f"2 jobs / 1 job x{two / one:.2f}"
        )


if __name__ == "__main__":
    main()
