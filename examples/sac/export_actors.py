"""Choose a SAC run's medium and expert actors on >= 50-episode evaluations and ship them.

    python examples/sac/export_actors.py --run outputs/sac/HalfCheetah-v5/seed0 --env HalfCheetah-v5 \
        --out torchrl_dadp/assets/sac/HalfCheetah-v5

Evaluates (stochastic policy, the data-collection mode) the checkpoints whose training evaluation
lies within ``--band`` of the medium target (D4RL's medium level for the env) and the ``--top`` best
ones (``--all``: every checkpoint), records the means in the run's ``index.json``, then copies the
chosen ``medium.pt`` / ``expert.pt`` with ``selection.json`` (both choices, the run's history, the
medium-replay digest) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from torchrl_dadp.data import normalized_score
from torchrl_dadp.data.generation.locomotion import (
    SELECTION_EPISODES,
    evaluate_checkpoints,
    export_actors,
    medium_target,
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, help="SAC run folder (examples/sac/sac.py)")
    parser.add_argument("--env", required=True, help="Gymnasium id, e.g. HalfCheetah-v5")
    parser.add_argument(
        "--out", required=True, help="folder for medium.pt, expert.pt, selection.json"
    )
    parser.add_argument("--episodes", type=int, default=SELECTION_EPISODES)
    parser.add_argument("--seed", type=int, default=20_000)
    parser.add_argument("--band", type=float, default=0.35, help="relative band around the target")
    parser.add_argument("--top", type=int, default=3, help="best checkpoints evaluated for expert")
    parser.add_argument("--all", action="store_true", help="evaluate every checkpoint")
    args = parser.parse_args(argv)

    index = json.loads((Path(args.run) / "index.json").read_text())
    target = medium_target(args.env)
    if args.all:
        frames = None
    else:
        near = {
            e["frames"] for e in index if abs(e["eval_return"] - target) <= args.band * abs(target)
        }
        best = {e["frames"] for e in sorted(index, key=lambda e: -e["eval_return"])[: args.top]}
        frames = sorted(near | best)
    evaluate_checkpoints(args.run, args.env, episodes=args.episodes, seed=args.seed, frames=frames)
    selection = export_actors(args.run, args.env, args.out)
    print(
        f"{args.env}: medium target {target:.1f} (D4RL-normalized {normalized_score(args.env, target):.1f})"
    )
    for key in ("medium", "expert"):
        e = selection[key]
        print(
            f"  {key}: {e['frames']:,} frames, {e['selection_episodes']} episodes: return "
            f"{e['selection_return']:.1f} ± {e['selection_se']:.1f} "
            f"(normalized {normalized_score(args.env, e['selection_return']):.1f})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
