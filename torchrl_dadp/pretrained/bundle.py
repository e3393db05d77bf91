"""Reading a bundle: :func:`read_pretrained` checks its format, entries, digest and the code
version it was made with, and returns a :class:`PretrainedBundle`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from torchrl_dadp.checkpoints import (
    CheckpointError,
    build_components,
    checked_payload,
    read_checkpoint_payload,
)
from torchrl_dadp.files import check_file_name
from torchrl_dadp.pretrained import digests
from torchrl_dadp.pretrained.codec import dequantize
from torchrl_dadp.pretrained.digests import (
    check_bundle_digest,
    check_shipped_digest,
)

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


def available_pretrained() -> list[str]:
    """Names of the bundles that ship with the package (``load_planner("pretrained:<name>")``)."""
    return sorted(p.stem for p in digests.PRETRAINED_DIR.glob("*.pt"))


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
        path = digests.PRETRAINED_DIR / f"{name}.pt"
        if not path.is_file():
            raise FileNotFoundError(
                f"{source!r}: no pretrained planner of that name; available: "
                f"{available_pretrained() or 'none'} (in {digests.PRETRAINED_DIR})"
            )
        return path
    return Path(source).expanduser()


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
        """The planner settings of evaluation ``tag`` (``""``: the main one); a ``KeyError`` names the tags there are."""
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
    # a shipped bundle, by name or by its path in the package: its digest is in SHA256SUMS
    shipped = isinstance(source, str) and source.startswith(PREFIX)
    shipped = shipped or path.resolve().parent == digests.PRETRAINED_DIR.resolve()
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
