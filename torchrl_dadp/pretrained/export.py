"""Writing a bundle: :func:`export_pretrained` packs a DADP app run folder into one file."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import torch

from torchrl_dadp.checkpoints import (
    PLANNER_FILE,
    _planner_folder,
    checked_payload,
    read_checkpoint_payload,
)
from torchrl_dadp.files import save_torch_atomic
from torchrl_dadp.pretrained import digests
from torchrl_dadp.pretrained.bundle import (
    BUNDLE_FORMAT,
    BUNDLE_VERSION,
    PARTS,
)
from torchrl_dadp.pretrained.codec import DTYPES, _encode_state
from torchrl_dadp.pretrained.digests import record_digest, write_bundle_digest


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
    if path.resolve().parent == digests.PRETRAINED_DIR:  # shipped: its digest goes with the package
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
                "observation_key": cfg["env"].get("observation_key") or "observation",
                "goal_key": cfg["env"].get("goal_key"),
            },
        )
        card["results"][tag] = {
            "eval": {
                "seed": cfg["eval"]["seed"],
                "episodes": cfg["eval"]["episodes"],
                # threads=null: the count the app chose (runtime.job_threads), as it recorded it
                "threads": cfg.get("threads") or record.get("machine", {}).get("threads"),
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
