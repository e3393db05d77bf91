"""Re-scoring a bundle on its card's episodes (:func:`evaluate_pretrained`) and the command line
``python -m torchrl_dadp.pretrained`` (list, export, evaluate)."""

from __future__ import annotations

import json
import os
import sys
import textwrap
import time
from pathlib import Path

import torch

from torchrl_dadp.checkpoints import CheckpointError, planner_from_payload
from torchrl_dadp.pretrained import digests
from torchrl_dadp.pretrained.bundle import (
    PARTS,
    PREFIX,
    available_pretrained,
    read_pretrained,
)
from torchrl_dadp.pretrained.codec import DTYPES
from torchrl_dadp.pretrained.export import export_pretrained
from torchrl_dadp.runtime import machine_record

SCORES_SUFFIX = ".scores.json"


def evaluate_pretrained(
    source,
    variant: str = "dadp-f",
    *,
    episodes: int | None = None,
    seed: int | None = None,
    tag: str = "",
    device=None,
    progress: bool = False,
    trust_code: bool = False,
) -> dict:
    """Evaluate a bundle as the DADP app evaluated its run: the card's task, all episodes at once
    (:func:`~torchrl_dadp.envs.evaluate_batched`), ``torch.manual_seed(seed)`` before them (the
    app's common random numbers). ``episodes`` / ``seed`` default to the card's evaluation of
    settings ``tag``; with the card's values (and its thread count) the scores are the card's.
    ``progress``: a tqdm bar of the episodes ended, on stderr. A card whose task would import a
    module it names (a ``custom`` env factory, a ``"module:Id"`` Gymnasium id) is an
    :class:`~torchrl_dadp.envs.UntrustedCodeError` unless ``trust_code``: a bundle's digest says
    it was not altered since it was written, not who wrote it.

    Returns:
        :func:`~torchrl_dadp.envs.evaluate_batched`'s summary (``score_mean``, ``score_se``,
        ``scores``, ...) and the episodes' ``seed``.
    """

    from torchrl_dadp.envs import EvalTask, evaluate_planner

    bundle = read_pretrained(source)
    if "task" not in bundle.card:
        raise CheckpointError(
            f"{bundle.origin}: its card names no task (export it from a run folder "
            "that holds results.json)"
        )
    task = EvalTask.from_record(bundle.card["task"], source=bundle.origin, trust_code=trust_code)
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
    summary, _, _ = evaluate_planner(planner, task, episodes=episodes, seed=seed, progress=progress)
    summary["seed"] = seed
    return summary


def shipped_scores(name: str) -> dict | None:
    """The shipped bundle ``name``'s own re-score (``assets/pretrained/<name>.scores.json``, written
    by ``evaluate --json`` when the bundle was made: its 8-bit / half-precision weights on the card's
    episodes), or ``None`` for a bundle without one. The reference ``evaluate`` compares with:
    the card's training run scored the full-precision weights, which the bundle rounds."""
    path = digests.PRETRAINED_DIR / f"{name}{SCORES_SUFFIX}"
    if not path.is_file():
        return None
    scores = json.loads(path.read_text())
    if "variants" not in scores:
        raise CheckpointError(f"{path}: expected an 'evaluate --json' record with 'variants'")
    return scores


def _shipped_name(source) -> str | None:
    """The shipped bundle's name when ``source`` is one (``pretrained:<name>`` or its file)."""
    if isinstance(source, str) and source.startswith(PREFIX):
        return source[len(PREFIX) :]
    path = Path(source).expanduser().resolve()
    if path.parent == digests.PRETRAINED_DIR.resolve() and path.suffix == ".pt":
        return path.stem
    return None


def _score(entry) -> str:
    return f"{entry['score_mean']:.1f} ± {entry['score_se']:.1f}" if entry else "—"


def _duration(seconds: float) -> str:
    return f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"


def _expected_times() -> str:
    """``evaluate --help``'s epilog: each shipped bundle's measured re-score time."""
    lines = []
    for name in available_pretrained():
        scores = shipped_scores(name)
        if scores is None:
            continue
        variants = scores["variants"]
        seconds = sum(v["wall_clock_s"] for v in variants.values())
        episodes = next(iter(variants.values()))["episodes"]
        machine = scores["machine"]
        lines.append(
            f"  pretrained:{name}: {len(variants)} variants x {episodes} episodes, "
            f"{_duration(seconds)} at {scores['threads']} thread(s) on a "
            f"{machine['cpus']}-CPU {machine['processor']} (measured)"
        )
    if not lines:
        return ""
    return "expected time with the card's episodes:\n" + "\n".join(lines)


def _parser():
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m torchrl_dadp.pretrained",
        description="Pretrained DADP planners: list the shipped bundles, export a run folder as "
        "a bundle, re-score a bundle on its card's episodes.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser(
        "list",
        help="the shipped bundles: task, storage, size, scores",
        description="The bundles that ship with the package (load_planner('pretrained:<name>')).",
    )
    export = sub.add_parser(
        "export",
        help="write a DADP run folder's planner as one bundle",
        description="Write a DADP run folder's trained planner (EMA diffusion model, J, VAEs, "
        "normalizers, every evaluation's planner settings, its results as the card) as one file.",
    )
    export.add_argument("run", help="the run folder (examples/dadp/dadp.py's output)")
    export.add_argument("out", help="the bundle file to write (.pt); written atomically")
    export.add_argument(
        "--dtype",
        default="float16",
        choices=DTYPES,
        help="storage precision of the weights (widened to float32 on loading; default float16)",
    )
    export.add_argument(
        "--int8",
        nargs="*",
        default=[],
        choices=PARTS,
        help="parts stored 8-bit per output channel instead (e.g. diffusion)",
    )
    export.add_argument(
        "--card", help="a JSON file of card entries to record (data, commands, ...)"
    )
    export.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    evaluate = sub.add_parser(
        "evaluate",
        help="score a bundle's variants on its card's episodes",
        description=textwrap.fill(
            "Score a bundle's planner variants as the DADP app scored its run: the card's "
            "task and episodes, all episodes batched, the same sampling noise for every variant. "
            "Prints one table row per variant beside the shipped bundle's own re-score (the "
            "reference: same weights) and the card's training run (full precision). A progress bar "
            "goes to stderr.",
            79,
        ),
        epilog=_expected_times(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    evaluate.add_argument(
        "source", help=f"pretrained:<name> (one of {available_pretrained()}) or a bundle file"
    )
    evaluate.add_argument(
        "--variants",
        nargs="*",
        default=None,
        help="planner variants to score (diffuser, dadp-f, dadp-i, or a named planner of the "
        "run); default: the variants the run evaluated",
    )
    evaluate.add_argument(
        "--episodes", type=int, default=None, help="episodes per variant (default: the card's)"
    )
    evaluate.add_argument(
        "--seed", type=int, default=None, help="the episodes' seed (default: the card's)"
    )
    evaluate.add_argument(
        "--tag",
        default="",
        help="which of the run's evaluations to repeat (e.g. validation; default: the main one)",
    )
    evaluate.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (the card's scores were measured at its eval threads, 1)",
    )
    evaluate.add_argument("--device", default=None, help="torch device (default: cpu)")
    evaluate.add_argument(
        "--trust-code",
        action="store_true",
        help="let the card's task import the module it names (an env factory, a 'module:Id' "
        "Gymnasium id); refused without it",
    )
    evaluate.add_argument(
        "--json", help="also write the scores here (the record shipped beside each bundle)"
    )
    return parser


def _list() -> int:
    print(
        "| name | task | storage | size | variants | dadp-f: shipped bundle | "
        "dadp-f: training run | card |\n|---|---|---|---|---|---|---|---|"
    )
    for name in available_pretrained():
        bundle = read_pretrained(PREFIX + name)
        card, task = bundle.card, bundle.card.get("task", {})
        results = card.get("results", {}).get("", {})
        shipped = (shipped_scores(name) or {}).get("variants", {})
        storage = bundle.storage["dtype"] + "".join(
            f", {part} int8" for part in bundle.storage.get("int8", [])
        )
        size = (digests.PRETRAINED_DIR / f"{name}.pt").stat().st_size / 1e6
        variants = bundle.planner_payload("").get("variants") or ["dadp-f"]
        print(
            f"| pretrained:{name} | {task.get('kind')} {task.get('name')} | {storage} | "
            f"{size:.1f} MB | {', '.join(variants)} | {_score(shipped.get('dadp-f'))} | "
            f"{_score(results.get('dadp-f'))} | {card.get('card', '—')} |"
        )
    return 0


def _evaluate(args) -> int:
    from tqdm.auto import tqdm

    if args.threads is not None:  # before any parallel region (a later call leaves workers)
        torch.set_num_threads(args.threads)
    bundle = read_pretrained(args.source)
    variants = args.variants or bundle.planner_payload(args.tag).get("variants") or ["dadp-f"]
    training = bundle.card.get("results", {}).get(args.tag, {})
    name = _shipped_name(args.source)
    shipped = shipped_scores(name) if name else None
    print(
        "| variant | score | episodes | shipped bundle (reference) | training run (full precision) |"
        "\n|---|---|---|---|---|",
        flush=True,
    )
    out = {}
    for variant in variants:
        tqdm.write(f"{variant}: scoring {bundle.origin}", file=sys.stderr)
        start = time.perf_counter()
        summary = evaluate_pretrained(
            bundle,
            variant,
            episodes=args.episodes,
            seed=args.seed,
            tag=args.tag,
            device=args.device,
            progress=True,
            trust_code=args.trust_code,
        )
        summary["wall_clock_s"] = time.perf_counter() - start
        out[variant] = summary
        reference = None
        if shipped is not None and shipped["tag"] == args.tag:
            reference = shipped["variants"].get(variant)
            # the reference holds for its own episodes only
            if reference and (reference["episodes"], shipped["seed"]) != (
                summary["episodes"],
                summary["seed"],
            ):
                reference = None
        print(
            f"| {variant} | {_score(summary)} | {summary['episodes']} | {_score(reference)} | "
            f"{_score(training.get(variant))} |",
            flush=True,
        )
    if args.json:
        from torchrl_dadp.files import atomic_path

        record = {
            "source": str(args.source),
            "tag": args.tag,
            "seed": next(iter(out.values()))["seed"],
            "threads": torch.get_num_threads(),
            "machine": {"processor": machine_record()["cpu"], "cpus": os.cpu_count()},
            "code_version": bundle.code_version,
            "variants": out,
        }
        with atomic_path(args.json, overwrite=True) as tmp:
            tmp.write_text(json.dumps(record, indent=1, default=float))
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "list":
            return _list()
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
        return _evaluate(args)
    except (ValueError, OSError, KeyError) as err:  # CheckpointError is a ValueError
        print(f"error: {err}", file=sys.stderr)
        return 2
