"""Pretrained planners: a trained DADP run in one file, with the code version that made it.

A bundle holds what :func:`torchrl_dadp.load_planner` needs and nothing else: the
diffusion model's EMA weights, J (when the run trained one), both dynamics VAEs, the
normalizers, the planner settings of every evaluation of the run (``planner.json`` and
``planner_<tag>.json``), the architecture (every parameter's name and shape) and the
versions of the code and the bundle format. Weights are stored in half precision (or
8-bit per output channel for the tensors named in ``int8``), and widened to float32 on
loading. A bundle that the installed code would build differently fails with one
:class:`~torchrl_dadp.checkpoints.CheckpointError` that names both code versions.

Bundles that ship with the package live in ``torchrl_dadp/assets/pretrained/<name>.pt``;
their cards (data, training command, protocol, scores) are in ``docs/pretrained/``.

Command line::

    python -m torchrl_dadp.pretrained export RUN_FOLDER out.pt [--int8 diffusion] [--card extra.json]
    python -m torchrl_dadp.pretrained evaluate pretrained:hopper-medium [--variants diffuser dadp-f]
        [--episodes 10] [--seed 0] [--json scores.json]

Examples:
    >>> from torchrl_dadp.pretrained import quantize_int8, dequantize
    >>> import torch
    >>> w = torch.tensor([[0.5, -1.0, 0.25], [2.0, 0.0, -2.0]])
    >>> q = quantize_int8(w)
    >>> q["int8"].dtype, q["scale"].flatten().tolist()
    (torch.int8, [0.007874015718698502, 0.015748031437397003])
    >>> bool((dequantize(q) - w).abs().max() <= q["scale"].max() / 2)
    True
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import torch

from torchrl_dadp.checkpoints import (
    PLANNER_FILE,
    CheckpointError,
    _planner_folder,
    build_components,
    checked_payload,
    planner_from_payload,
    read_checkpoint_payload,
)
from torchrl_dadp.files import check_file_name, save_torch_atomic, sha256_of

__all__ = [
    "DIGESTS_FILE",
    "PRETRAINED_DIR",
    "PretrainedBundle",
    "check_bundle_digest",
    "check_shipped_digest",
    "digest_path",
    "write_bundle_digest",
    "record_digest",
    "recorded_digests",
    "available_pretrained",
    "export_pretrained",
    "read_pretrained",
    "evaluate_pretrained",
    "card_summary",
    "is_bundle_source",
    "quantize_int8",
    "dequantize",
]

PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "assets" / "pretrained"
# the SHA-256 of every shipped bundle (sha256sum's format), checked when one is read
DIGESTS_FILE = PRETRAINED_DIR / "SHA256SUMS"
BUNDLE_FORMAT = "torchrl_dadp.pretrained"
BUNDLE_VERSION = 1
BUNDLE_ENTRIES = (
    "format_version",
    "code_version",
    "storage",
    "components",
    "architecture",
    "planners",
    "card",
)
PREFIX = "pretrained:"
PARTS = ("diffusion", "return", "forward", "inverse")
DTYPES = ("float16", "bfloat16", "float32")


def available_pretrained() -> list[str]:
    """Names of the bundles that ship with the package (``load_planner("pretrained:<name>")``)."""
    return sorted(p.stem for p in PRETRAINED_DIR.glob("*.pt"))


def is_bundle_source(source) -> bool:
    """Whether ``load_planner(source)`` means a bundle: ``"pretrained:<name>"``, a bundle file or a
    :class:`PretrainedBundle` already read."""
    if isinstance(source, PretrainedBundle):
        return True
    if isinstance(source, str) and source.startswith(PREFIX):
        return True
    path = Path(source).expanduser()
    return path.is_file() and path.suffix == ".pt"


def _resolve(source) -> Path:
    if isinstance(source, str) and source.startswith(PREFIX):
        name = check_file_name(source[len(PREFIX) :], "pretrained name")
        path = PRETRAINED_DIR / f"{name}.pt"
        if not path.is_file():
            raise FileNotFoundError(
                f"{source!r}: no pretrained planner of that name; available: "
                f"{available_pretrained() or 'none'} (in {PRETRAINED_DIR})"
            )
        return path
    return Path(source).expanduser()


def _digest_lines(file: Path) -> dict[str, str]:
    """``{file name: SHA-256}`` of a ``sha256sum`` file; a line that is not ``<64 hex digits>
    <name>`` is a :class:`CheckpointError` naming the file and the line."""
    out = {}
    for number, line in enumerate(file.read_text().splitlines(), 1):
        if not line.strip():
            continue
        digest, _, name = line.strip().partition(" ")
        name = name.strip().lstrip("*")
        if not (len(digest) == 64 and all(c in "0123456789abcdef" for c in digest) and name):
            raise CheckpointError(
                f"{file}: line {number} is not a SHA-256 line ('<64 lowercase hex digits>  "
                f"<file name>'): {line[:80]!r}"
            )
        out[name] = digest
    return out


def recorded_digests() -> dict[str, str]:
    """``{file name: SHA-256}`` of the shipped bundles (:data:`DIGESTS_FILE`)."""
    return _digest_lines(DIGESTS_FILE) if DIGESTS_FILE.is_file() else {}


def digest_path(path: str | os.PathLike) -> Path:
    """Where a bundle outside the package keeps its SHA-256: ``<bundle>.sha256`` beside it."""
    path = Path(path)
    return path.with_name(f"{path.name}.sha256")


def write_bundle_digest(path: str | os.PathLike) -> str:
    """Record a bundle's SHA-256 in :func:`digest_path` (``sha256sum``'s format), as
    :func:`export_pretrained` does: do it by hand only for a file you trust. Returns it."""
    from torchrl_dadp.files import write_text_atomic

    path = Path(path)
    digest = sha256_of(path)
    write_text_atomic(digest_path(path), f"{digest}  {path.name}\n")
    return digest


def check_bundle_digest(path: Path) -> None:
    """Refuse a bundle read by path whose bytes are not the ones its :func:`digest_path` records
    (a corrupted copy, a truncated download), or that has none."""
    side = digest_path(path)
    if not side.is_file():
        raise CheckpointError(
            f"{path}: no {side.name} beside it (the SHA-256 that export_pretrained writes with a "
            "bundle, checked when it is read): copy it with the bundle, export the bundle again, "
            "or record it with torchrl_dadp.pretrained.write_bundle_digest(path) if you trust "
            "the file"
        )
    recorded = _digest_lines(side)
    if path.name not in recorded:
        raise CheckpointError(f"{side}: holds no SHA-256 for {path.name} ({sorted(recorded)})")
    actual = sha256_of(path)
    if actual != recorded[path.name]:
        raise CheckpointError(
            f"{path}: SHA-256 {actual} is not the {recorded[path.name]} recorded in {side}: the "
            "file is corrupted or was replaced"
        )


def check_shipped_digest(path: Path) -> None:
    """Refuse a shipped bundle whose bytes are not the ones recorded in the package (a corrupted
    download, a truncated file or a replaced one)."""
    recorded = recorded_digests().get(path.name)
    if recorded is None:
        raise CheckpointError(
            f"{path}: a shipped bundle without a recorded SHA-256 in {DIGESTS_FILE}; record it "
            "with record_digest(path) when shipping it"
        )
    actual = sha256_of(path)
    if actual != recorded:
        raise CheckpointError(
            f"{path}: SHA-256 {actual} is not the {recorded} recorded in {DIGESTS_FILE}: the file "
            "is corrupted or was replaced; reinstall the package"
        )


def record_digest(path: str | os.PathLike) -> str:
    """Record a bundle's SHA-256 in :data:`DIGESTS_FILE` (shipping it: the bundle must lie in
    :data:`PRETRAINED_DIR`); returns the digest."""
    from torchrl_dadp.files import atomic_path

    path = Path(path)
    if path.resolve().parent != PRETRAINED_DIR:
        raise ValueError(f"{path}: only bundles in {PRETRAINED_DIR} are shipped")
    digests = {**recorded_digests(), path.name: sha256_of(path)}
    with atomic_path(DIGESTS_FILE, overwrite=True) as tmp:
        tmp.write_text("".join(f"{d}  {n}\n" for n, d in sorted(digests.items())))
    return digests[path.name]


# ---------------------------------------------------------------------------
# Storage of the weights


def quantize_int8(tensor: torch.Tensor) -> dict:
    """Symmetric 8-bit quantization per output channel (dim 0): ``{"int8", "scale"}``, with
    ``|dequantize(q) − w| ≤ scale / 2`` element-wise."""
    flat = tensor.detach().float().reshape(tensor.shape[0], -1)
    scale = flat.abs().amax(dim=1, keepdim=True).clamp_min(1e-12) / 127.0
    q = torch.round(flat / scale).clamp(-127, 127).to(torch.int8)
    return {"int8": q.reshape(tensor.shape), "scale": scale.reshape(-1, *[1] * (tensor.dim() - 1))}


def dequantize(entry) -> torch.Tensor:
    """The float32 tensor of a stored entry (a tensor of any float dtype, or :func:`quantize_int8`'s)."""
    if isinstance(entry, dict):
        return entry["int8"].float() * entry["scale"]
    return entry.float() if entry.is_floating_point() else entry


def _encode_state(state: Mapping[str, torch.Tensor], dtype: torch.dtype, int8: bool) -> dict:
    out = {}
    for key, value in state.items():
        value = value.detach().cpu()
        if not value.is_floating_point():
            out[key] = value
        elif int8 and value.dim() >= 2 and value.numel() >= 1024:
            out[key] = quantize_int8(value)
        else:
            out[key] = value.to(dtype)
    return out


# ---------------------------------------------------------------------------
# Export


def export_pretrained(
    run,
    path: str | os.PathLike,
    *,
    dtype: str = "float16",
    int8: Iterable[str] = (),
    card: Mapping | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the trained planner of a DADP run folder as one bundle file (atomically).

    Args:
        run: the app's run folder (or its ``checkpoints/``), after its evaluation stage.
        path: the bundle to write (``torchrl_dadp/assets/pretrained/<name>.pt`` to ship it).

    Keyword Args:
        dtype (str): storage of the weights, ``"float16"`` (default), ``"bfloat16"`` or
            ``"float32"``; normalizers stay float32.
        int8: the parts (``"diffusion"``, ``"return"``, ``"forward"``, ``"inverse"``) whose
            weight matrices are stored 8-bit per output channel (:func:`quantize_int8`).
        card (Mapping): what the bundle's card reports besides what the run folder says
            (data, commands, wall clock): JSON-compatible, returned by :func:`read_pretrained`.
            From the run's ``results.json`` / ``results_<tag>.json`` the bundle records the
            task (``card["task"]``: :class:`~torchrl_dadp.envs.EvalTask`'s fields), the
            app's task name and preset, and per settings tag the evaluation (seed, episodes) and
            each variant's scores (``card["results"][tag][variant]``).
        overwrite (bool): replace an existing file.
    """
    from torchrl_dadp._version import __version__

    if dtype not in DTYPES:
        raise ValueError(f"dtype={dtype!r}: expected one of {DTYPES}")
    int8 = set(int8)
    if int8 - set(PARTS):
        raise ValueError(f"int8={sorted(int8)}: expected names from {PARTS}")
    folder = _planner_folder(run, PLANNER_FILE) if _has_planner(run) else _any_planner_folder(run)
    planners = {}
    for file in sorted(folder.glob("planner*.json")):
        tag = "" if file.name == PLANNER_FILE else file.stem[len("planner_") :]
        planners[tag] = json.loads(file.read_text())
    components, architecture = {}, {}
    for part in PARTS:
        file = folder / f"{part}.pt"
        if not file.is_file():
            continue
        payload = read_checkpoint_payload(file)
        checked_payload(payload, file)  # a foreign file fails here, naming it
        state = payload["state"]
        weights = state.get("ema", state["model"]) if part == "diffusion" else state["model"]
        key = "ema" if part == "diffusion" else "model"
        architecture[part] = {k: list(v.shape) for k, v in weights.items()}
        components[part] = {
            **{k: v for k, v in payload.items() if k != "state"},
            "state": {key: _encode_state(weights, getattr(torch, dtype), part in int8)},
        }
    if "diffusion" not in components:
        raise FileNotFoundError(f"{folder}: no diffusion.pt; expected a DADP run's checkpoints/")
    card = {**_card_from_results(folder, planners), **dict(card or {})}
    bundle = {
        "format": BUNDLE_FORMAT,
        "format_version": BUNDLE_VERSION,
        "code_version": __version__,
        "torch_version": torch.__version__.split("+")[0],
        "storage": {"dtype": dtype, "int8": sorted(int8)},
        "components": components,
        "architecture": architecture,
        "planners": planners,
        "card": json.loads(json.dumps(card)),  # JSON-compatible, checked here
    }
    path = Path(path)
    save_torch_atomic(bundle, path, overwrite=overwrite)
    if path.resolve().parent == PRETRAINED_DIR:  # shipped: its digest goes with the package
        record_digest(path)
    else:  # beside it, checked when it is read by path
        write_bundle_digest(path)
    return path


RESULT_FIELDS = (
    "episodes",
    "score_mean",
    "score_se",
    "scores",
    "return_mean",
    "d4rl_score",
    "episode_length_mean",
)


def _card_from_results(folder: Path, planners: Mapping[str, dict]) -> dict:
    """The task and every evaluation's scores, from the app's ``results[_<tag>].json`` beside
    ``checkpoints/`` (nothing when the run folder has none)."""
    card: dict = {"results": {}}
    for tag in planners:
        file = folder.parent / (f"results_{tag}.json" if tag else "results.json")
        if not file.is_file():
            continue
        record = json.loads(file.read_text())
        cfg = record["config"]
        card.setdefault("task_name", record["task"])
        card.setdefault("preset", record.get("preset"))
        card.setdefault(
            "task",
            {
                "kind": cfg["env"]["kind"],
                "name": cfg["env"]["name"],
                "multi_goal": bool(cfg["env"].get("multi_goal", False)),
                "level": cfg["data"]["level"],
                "max_episode_steps": cfg["env"].get("max_episode_steps"),
            },
        )
        card["results"][tag] = {
            "eval": {
                "seed": cfg["eval"]["seed"],
                "episodes": cfg["eval"]["episodes"],
                "threads": cfg.get("threads"),
            },
            "score_name": record["score_name"],
            **{
                variant: {k: summary[k] for k in RESULT_FIELDS if k in summary}
                for variant, summary in record["variants"].items()
            },
        }
    return card if card["results"] else {}


def _has_planner(run) -> bool:
    run = Path(run)
    return any((f / PLANNER_FILE).is_file() for f in (run / "checkpoints", run))


def _any_planner_folder(run) -> Path:
    run = Path(run).expanduser()
    for folder in (run / "checkpoints", run):
        if any(folder.glob("planner_*.json")):
            return folder
    raise FileNotFoundError(
        f"{run.resolve()}: no planner.json or planner_<tag>.json there or in its checkpoints/; "
        "expected the run folder of examples/dadp/dadp.py after its evaluation stage"
    )


# ---------------------------------------------------------------------------
# Read


@dataclass
class PretrainedBundle:
    """A bundle read back: its component payloads (weights widened to float32), planner settings
    per evaluation tag, card metadata and the versions it was made with."""

    origin: str
    code_version: str
    format_version: int
    storage: dict
    components: dict
    architecture: dict
    planners: dict
    card: dict

    def planner_payload(self, tag: str = "") -> dict:
        if tag not in self.planners:
            raise KeyError(
                f"{self.origin}: no planner settings tagged {tag!r}; it holds {sorted(self.planners)}"
            )
        return self.planners[tag]

    def build_components(self):
        """``(diffusion model, normalization, J or None, VAEs)`` rebuilt by the installed code; an
        architecture it builds differently is one :class:`CheckpointError` naming both versions."""
        from torchrl_dadp._version import __version__

        def mismatch(detail):
            return CheckpointError(
                f"{self.origin}: made with torchrl_dadp {self.code_version} (bundle format "
                f"{self.format_version}); the installed torchrl_dadp {__version__} builds it "
                f"differently: {detail}. Install torchrl_dadp=={self.code_version}, or re-export "
                "the bundle from its run folder with this version (export_pretrained)"
            )

        payloads = {
            part: checked_payload(payload, f"{self.origin} [{part}]", component=_component(part))
            for part, payload in self.components.items()
        }
        try:
            model, normalization, return_predictor, vaes = build_components(payloads)
        except (CheckpointError, TypeError, KeyError, ValueError) as err:
            raise mismatch(f"{type(err).__name__}: {err}") from err
        built = {"diffusion": model, "return": return_predictor, **vaes}
        for part, shapes in self.architecture.items():
            have = {k: list(v.shape) for k, v in built[part].state_dict().items()}
            if have != shapes:
                diff = sorted(set(have) ^ set(shapes)) or [
                    k for k in shapes if have[k] != shapes[k]
                ]
                raise mismatch(
                    f"{part}: parameters {diff[:3]} differ from the recorded architecture"
                )
        return model, normalization, return_predictor, vaes


def _component(part: str) -> str:
    return "dynamics" if part in ("forward", "inverse") else part


def read_pretrained(source) -> PretrainedBundle:
    """Read a bundle: ``"pretrained:<name>"`` (shipped) or a bundle file's path (a bundle already
    read is returned as it is)."""
    if isinstance(source, PretrainedBundle):
        return source
    path = _resolve(source)
    origin = f"{source} ({path})" if str(source).startswith(PREFIX) else str(path)
    shipped = isinstance(source, str) and source.startswith(PREFIX)
    if shipped:
        check_shipped_digest(path)
    raw = read_checkpoint_payload(path)  # weights only: nothing in it runs
    if not isinstance(raw, dict) or raw.get("format") != BUNDLE_FORMAT:
        raise CheckpointError(
            f"{origin}: not a pretrained planner bundle (a component checkpoint loads with "
            "load_checkpoint; a run folder with load_planner(folder))"
        )
    if not shipped:
        check_bundle_digest(path)
    missing = [k for k in BUNDLE_ENTRIES if k not in raw]
    if missing:
        raise CheckpointError(
            f"{origin}: a malformed bundle, without {missing} (a bundle holds {list(BUNDLE_ENTRIES)})"
        )
    try:
        version = int(raw["format_version"])
    except (TypeError, ValueError):
        raise CheckpointError(
            f"{origin}: a malformed bundle, format_version={raw['format_version']!r} (expected an int)"
        ) from None
    if version > BUNDLE_VERSION:
        from torchrl_dadp._version import __version__

        raise CheckpointError(
            f"{origin}: bundle format {version} (torchrl_dadp {raw['code_version']}) "
            f"is newer than this torchrl_dadp {__version__} reads (format {BUNDLE_VERSION}); upgrade"
        )
    if not isinstance(raw["components"], dict) or "diffusion" not in raw["components"]:
        raise CheckpointError(f"{origin}: a malformed bundle, no 'diffusion' among its components")
    _check_entries(raw, origin)
    components = {}
    for part, payload in raw["components"].items():
        try:
            state = {
                key: {k: dequantize(v) for k, v in weights.items()}
                for key, weights in payload["state"].items()
            }
        except (KeyError, TypeError, AttributeError) as err:
            raise CheckpointError(
                f"{origin}: a malformed bundle, component {part!r} has no readable weights "
                f"({type(err).__name__}: {err})"
            ) from err
        components[part] = {**payload, "state": state}
    return PretrainedBundle(
        origin=origin,
        code_version=raw["code_version"],
        format_version=version,
        storage=raw["storage"],
        components=components,
        architecture=raw["architecture"],
        planners=raw["planners"],
        card=raw["card"],
    )


def _check_entries(raw: dict, origin: str) -> None:
    """The bundle's entries have the types a bundle holds; else one :class:`CheckpointError`."""

    def fail(entry, expected):
        raise CheckpointError(f"{origin}: a malformed bundle, {entry} is not {expected}")

    def str_keyed(value):
        return isinstance(value, dict) and all(isinstance(k, str) for k in value)

    if not isinstance(raw["code_version"], str):
        fail("code_version", "a version string")
    if not str_keyed(raw["storage"]):
        fail("storage", "a dict")
    if not str_keyed(raw["card"]):
        fail("card", "a dict")
    if not str_keyed(raw["planners"]) or not all(str_keyed(v) for v in raw["planners"].values()):
        fail("planners", "a dict of planner settings (dicts) by tag")
    architecture = raw["architecture"]
    if not str_keyed(architecture) or not all(
        str_keyed(shapes)
        and all(
            isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape)
            for shape in shapes.values()
        )
        for shapes in architecture.values()
    ):
        fail("architecture", "a dict of parameter shapes (lists of ints) by component")
    for part, payload in raw["components"].items():
        if part not in PARTS:
            fail(f"component {part!r}", f"one of {PARTS}")
        if not str_keyed(payload) or not str_keyed(payload.get("state")):
            fail(f"component {part!r}", "a checkpoint payload with a 'state' dict")
        if not str_keyed(payload.get("normalizers", {})) or not str_keyed(
            payload.get("hparams", {})
        ):
            fail(f"component {part!r}'s normalizers or hparams", "a dict")
    for part in architecture:
        if part not in raw["components"]:
            fail(f"architecture entry {part!r}", "a component of the bundle")


def card_summary(source) -> dict:
    """What a bundle's card must state about it (the JSON block of ``docs/pretrained/<name>.md``,
    checked by the tests): size, versions (the package's, the bundle format's, the simulator's),
    storage, task, planner settings, evaluation, scores."""
    from torchrl_dadp.envs.simulator import SIMULATOR

    path = _resolve(source)
    bundle = read_pretrained(source)
    main = bundle.planner_payload("" if "" in bundle.planners else sorted(bundle.planners)[0])
    results = bundle.card.get("results", {}).get("", {})
    return {
        "size_mb": round(path.stat().st_size / 1e6, 1),
        "code_version": bundle.code_version,
        "format_version": bundle.format_version,
        "storage": bundle.storage,
        "parts": sorted(bundle.components),
        "task": bundle.card.get("task"),
        "planner": main["planner"],
        "training_horizon": main["training_horizon"],
        "eval": results.get("eval"),
        "scores": {
            variant: {
                k: round(v, 2) if isinstance(v, float) else v
                for k, v in entry.items()
                if k in ("score_mean", "score_se", "episodes")
            }
            for variant, entry in results.items()
            if isinstance(entry, dict) and "score_mean" in entry
        },
        "settings_tags": sorted(bundle.planners),
        # the simulator its scores were measured with (a run on another mujoco warns)
        "simulator": dict(SIMULATOR),
    }


# ---------------------------------------------------------------------------
# Evaluate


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


# ---------------------------------------------------------------------------
# Command line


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
