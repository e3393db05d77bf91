"""How much does the alignment term change a trained planner's plans and actions?

    python sota-check/guidance_effect.py RUN_DIR --data DATASET.hdf5 [--states 64] \
        [--betas 0.1 1 10] [--set sampler=ddim num_sample_steps=3] [--out OUT.md]

Plans ``--states`` states drawn from the dataset (``--seed``) with the run's trained planner as
``diffuser`` (β = 0) and as DADP-F and DADP-I at each β, every setting with the same sampling noise
(common random numbers), and prints per setting: the simulator's inconsistency of the plans (sim E,
normalized units: ``torchrl_dadp.envs.check_plans``), E^F and E^I of the same plans under the run's VAEs
(Eqs. 16–17), and how far the executed action a_0 and the whole plan moved from the unaligned plan
of the same state and noise (RMS over entries, normalized units). Locomotion runs (the MuJoCo envs).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import h5py
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_dadp import load_planner
from torchrl_dadp.checkpoints import load_dynamics_checkpoint
from torchrl_dadp.envs import LocomotionSimulator, check_plans, check_trusted
from torchrl_dadp.modules import DynamicsEnergy
from torchrl_dadp.modules.planner import parse_changes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="an examples/dadp/dadp.py run folder")
    parser.add_argument("--data", type=Path, required=True, help="the run's dataset (D4RL HDF5)")
    parser.add_argument("--states", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--betas", type=float, nargs="+", default=[0.1, 1.0, 10.0])
    parser.add_argument("--set", nargs="*", default=[], help="planner settings, e.g. sampler=ddim")
    parser.add_argument("--out", type=Path)
    parser.add_argument(
        "--trust-code", action="store_true", help="let the run's env id import what it names"
    )
    args = parser.parse_args(argv)

    results = args.run / "results.json"
    record = json.loads(results.read_text())
    env_id = record["config"]["env"]["name"]
    check_trusted("locomotion", env_id, source=results, trust_code=args.trust_code)
    overrides = parse_changes(args.set)
    with h5py.File(args.data, "r") as f:
        observations = torch.as_tensor(f["observations"][:], dtype=torch.float32)
    g = torch.Generator().manual_seed(args.seed)
    starts = observations[torch.randint(len(observations), (args.states,), generator=g)]

    folder = args.run / "checkpoints"
    vaes = {
        kind: load_dynamics_checkpoint(folder / f"{kind}.pt", kind=kind)[0].eval()
        for kind in ("forward", "inverse")
    }
    settings = [("diffuser", 0.0)] + [(v, b) for v in ("dadp-f", "dadp-i") for b in args.betas]
    rows, reference, energies = [], None, None
    simulator = LocomotionSimulator(env_id)
    for variant, beta in settings:
        extra = {}
        if variant == "dadp-f":
            extra["beta_forward"] = beta
        elif variant == "dadp-i":
            extra["beta_inverse"] = beta
        planner = load_planner(args.run, variant, **overrides, **extra)
        layout = planner.layout
        if energies is None:  # E^F and E^I of every setting's plans under the run's VAEs
            energies = {k: DynamicsEnergy(v, layout) for k, v in vaes.items()}
        torch.manual_seed(args.seed)  # the same sampling noise for every setting
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            out = planner(TensorDict({"observation": starts.clone()}, batch_size=[args.states]))
        plans = out["planner", "trajectory"]
        diverged = int((~torch.isfinite(plans).flatten(1).all(-1)).sum())
        if diverged == len(plans):  # the guided chain left the floats: nothing to check
            nan = float("nan")
            check = {"sim_e_normalized": nan, "vae_e_forward": nan, "vae_e_inverse": nan}
        else:
            check = check_plans(
                plans,
                simulator,
                layout,
                normalization=planner.normalization,
                energies=energies,
            )
        obs, act = layout.unpack(plans)
        normalized = torch.cat(
            [
                planner.normalization.normalize("observation", obs),
                planner.normalization.normalize("action", act),
            ],
            -1,
        )
        if reference is None:
            reference = normalized
        shift = (normalized - reference).pow(2)  # non-finite plans make it nan
        a = layout.observation_dim
        rows.append(
            (
                variant,
                beta,
                diverged,
                check["sim_e_normalized"],
                check["vae_e_forward"],
                check["vae_e_inverse"],
                float(shift[:, 0, a:].mean().sqrt()),
                float(shift.mean().sqrt()),
            )
        )
    simulator.close()
    lines = [
        f"{args.run}: {args.states} dataset states (seed {args.seed}), planner {overrides or 'as run'}",
        "",
        "| variant | β | sim E norm. | E_F (VAE) | E_I (VAE) | RMS Δa_0 vs β = 0 | RMS Δplan vs β = 0 "
        "| non-finite plans |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for variant, beta, diverged, sim_e, ef, ei, da, dp in rows:
        lines.append(
            f"| {variant} | {beta:g} | {sim_e:.4g} | {ef:.4g} | {ei:.4g} | {da:.3g} | {dp:.3g} "
            f"| {diverged} of {args.states} |"
        )
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(text + "\n")
        os.replace(tmp, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
