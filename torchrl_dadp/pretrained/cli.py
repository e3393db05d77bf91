"""Re-scoring a bundle on its card's episodes (:func:`evaluate_pretrained`) and the command line
``python -m torchrl_dadp.pretrained`` (export, evaluate)."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from torchrl_dadp.checkpoints import CheckpointError, planner_from_payload
from torchrl_dadp.pretrained.bundle import PARTS, read_pretrained
from torchrl_dadp.pretrained.codec import DTYPES
from torchrl_dadp.pretrained.export import export_pretrained


def evaluate_pretrained(
    source,
    variant: str = "dadp-f",
    *,
    episodes: int | None = None,
    seed: int | None = None,
    tag: str = "",
    device=None,
) -> dict:
    """Evaluate a bundle as the DADP app evaluated its run: the card's task, all episodes at once
    (:func:`~torchrl_dadp.envs.evaluate_batched`), ``torch.manual_seed(seed)`` before them (the
    app's common random numbers). ``episodes`` / ``seed`` default to the card's evaluation of
    settings ``tag``; with the card's values (and its thread count) the scores are the card's.

    Returns:
        :func:`~torchrl_dadp.envs.evaluate_batched`'s summary (``score_mean``, ``score_se``,
        ``scores``, ...).
    """

    from torchrl_dadp.envs import EvalTask, evaluate_planner

    bundle = read_pretrained(source)
    if "task" not in bundle.card:
        raise CheckpointError(
            f"{bundle.origin}: its card names no task (export it from a run folder "
            "that holds results.json)"
        )
    task = EvalTask(**bundle.card["task"])
    reference = bundle.card.get("results", {}).get(tag, {}).get("eval", {})
    episodes = int(reference.get("episodes", 10) if episodes is None else episodes)
    seed = int(reference.get("seed", 0) if seed is None else seed)
    probe = task.make_env(None)
    action_spec = probe.action_spec  # the planner clamps its actions to the env's bounds
    probe.close()
    planner = planner_from_payload(
        bundle.origin,
        bundle.planner_payload(tag),
        bundle.build_components,
        variant,
        action_spec=action_spec,
        device=device,
    )
    summary, _, _ = evaluate_planner(planner, task, episodes=episodes, seed=seed)
    return summary


def _parser():
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m torchrl_dadp.pretrained", description=__doc__.split("\n")[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)
    export = sub.add_parser("export", help="write a DADP run folder's planner as one bundle")
    export.add_argument("run")
    export.add_argument("out")
    export.add_argument("--dtype", default="float16", choices=DTYPES)
    export.add_argument("--int8", nargs="*", default=[], choices=PARTS)
    export.add_argument(
        "--card", help="a JSON file of card entries to record (data, commands, ...)"
    )
    export.add_argument("--overwrite", action="store_true")
    evaluate = sub.add_parser("evaluate", help="score a bundle's variants on its card's episodes")
    evaluate.add_argument("source", help="pretrained:<name> or a bundle file")
    evaluate.add_argument("--variants", nargs="*", default=None)
    evaluate.add_argument("--episodes", type=int, default=None)
    evaluate.add_argument("--seed", type=int, default=None)
    evaluate.add_argument("--tag", default="")
    evaluate.add_argument("--threads", type=int, default=None)
    evaluate.add_argument("--device", default=None)
    evaluate.add_argument("--json", help="also write the summaries here")
    return parser


def main(argv=None) -> int:
    import sys

    args = _parser().parse_args(argv)
    try:
        if args.command == "export":
            card = json.loads(Path(args.card).read_text()) if args.card else None
            path = export_pretrained(
                args.run,
                args.out,
                dtype=args.dtype,
                int8=args.int8,
                card=card,
                overwrite=args.overwrite,
            )
            print(f"{path}: {path.stat().st_size / 1e6:.2f} MB")
            return 0
        if args.threads is not None:  # before any parallel region (a later call leaves workers)
            torch.set_num_threads(args.threads)
        bundle = read_pretrained(args.source)
        variants = args.variants or bundle.planner_payload(args.tag).get("variants") or ["dadp-f"]
        reference = bundle.card.get("results", {}).get(args.tag, {})
        print("| variant | score | episodes | card |\n|---|---|---|---|")
        out = {}
        for variant in variants:
            out[variant] = summary = evaluate_pretrained(
                bundle,
                variant,
                episodes=args.episodes,
                seed=args.seed,
                tag=args.tag,
                device=args.device,
            )
            card = reference.get(variant)
            ref = f"{card['score_mean']:.1f} ± {card['score_se']:.1f}" if card else "—"
            print(
                f"| {variant} | {summary['score_mean']:.1f} ± {summary['score_se']:.1f} | "
                f"{summary['episodes']} | {ref} |",
                flush=True,
            )
        if args.json:
            from torchrl_dadp.files import atomic_path

            with atomic_path(args.json, overwrite=True) as tmp:
                tmp.write_text(json.dumps(out, indent=1, default=float))
        return 0
    except (ValueError, OSError, KeyError) as err:  # CheckpointError is a ValueError
        print(f"error: {err}", file=sys.stderr)
        return 2
