"""One checkpoint file per trained component: weights, normalization and resolved hyperparameters.

Loading needs no dataset (Diffuser's loader rebuilds its dataset to recover
the normalizer): the statistics of the component's
:class:`~torchrl_dadp.normalization.Normalization` travel in the file. Files are
written atomically (temporary file + rename), and loading into mismatched
dimensions raises a :class:`CheckpointError` naming the file and the sizes.

Components: ``"diffusion"`` (:class:`~torchrl_dadp.modules.TrajectoryDiffusion`
over a :class:`~torchrl_dadp.modules.TemporalUnet`, with its EMA weights),
``"return"`` (:class:`~torchrl_dadp.modules.ReturnPredictor` and its target
normalization), ``"dynamics"`` (a forward or inverse dynamics VAE).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from torchrl_dadp.files import atomic_path, check_file_name, save_torch_atomic
from torchrl_dadp.modules import (
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
)
from torchrl_dadp.modules.planner import PlannerSpec, make_planner
from torchrl_dadp.normalization import Normalization, as_normalization

__all__ = [
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "save_diffusion_checkpoint",
    "load_diffusion_checkpoint",
    "save_return_checkpoint",
    "load_return_checkpoint",
    "save_dynamics_checkpoint",
    "load_dynamics_checkpoint",
    "save_planner_spec",
    "planner_from_payload",
    "named_planner",
    "read_run_planner",
    "snapshot_path",
    "snapshots_of",
]

FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded as asked (wrong component, dimensions or content)."""


def save_checkpoint(
    path: str | os.PathLike,
    *,
    component: str,
    state: Mapping[str, Any],
    hparams: Mapping[str, Any],
    normalization=None,
    extra: Mapping[str, Any] | None = None,
    overwrite: bool = True,
) -> Path:
    """Write ``{component, state, hparams, normalization, extra}`` atomically with ``torch.save``."""
    payload = {
        "format_version": FORMAT_VERSION,
        "component": component,
        "state": dict(state),
        "hparams": dict(hparams),
        "normalizers": as_normalization(normalization).state(),
        "extra": dict(extra or {}),
    }
    path = Path(path)
    save_torch_atomic(payload, path, overwrite=overwrite)
    return path


def read_checkpoint_payload(path: str | os.PathLike) -> dict:
    """The raw payload of a checkpoint file (``torch.load`` with ``weights_only``), or one clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for truncated or foreign files
        raise CheckpointError(
            f"{path}: not a readable checkpoint ({type(err).__name__}: {err})"
        ) from err


def checked_payload(payload, origin, *, component: str | None = None) -> dict:
    """Validate a component payload read from ``origin`` (a file, or a part of a pretrained bundle)
    and rebuild its normalization."""
    if not isinstance(payload, dict) or "component" not in payload:
        raise CheckpointError(f"{origin}: not a torchrl_dadp checkpoint (no 'component' entry)")
    if component is not None and payload["component"] != component:
        raise CheckpointError(
            f"{origin}: holds a {payload['component']!r} checkpoint, expected {component!r}"
        )
    payload = dict(payload)
    payload["normalizers"] = Normalization.from_state(payload.get("normalizers", {}))
    payload["path"] = origin
    return payload


def load_checkpoint(path: str | os.PathLike, *, component: str | None = None) -> dict:
    """Read a checkpoint; ``component`` checks its kind."""
    path = Path(path)
    return checked_payload(read_checkpoint_payload(path), path, component=component)


def _check_dims(path, hparams, observation_dim, action_dim):
    for name, expected in (("observation_dim", observation_dim), ("action_dim", action_dim)):
        if expected is not None and hparams[name] != expected:
            raise CheckpointError(
                f"{path}: checkpoint has {name}={hparams[name]}, but {expected} was expected "
                "(was it trained on another environment?)"
            )


def _load_state(path, module, state):
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the model ({err})") from err


# ---------------------------------------------------------------------------


def save_diffusion_checkpoint(
    path,
    model: TrajectoryDiffusion,
    *,
    ema_state: Mapping[str, torch.Tensor] | None = None,
    normalization=None,
    extra=None,
) -> Path:
    """Save a trajectory diffusion model (and its EMA weights, e.g. ``loss.target_diffusion_model_params``)."""
    state = {"model": model.state_dict()}
    if ema_state is not None:
        state["ema"] = {k: v.detach().cpu() for k, v in ema_state.items()}
    hparams = {**model.hparams, "denoiser": model.denoiser.hparams}
    return save_checkpoint(
        path,
        component="diffusion",
        state=state,
        hparams=hparams,
        normalization=normalization,
        extra=extra,
    )


def load_diffusion_checkpoint(path, *, use_ema: bool = True, observation_dim=None, action_dim=None):
    """Rebuild ``(model, normalization, checkpoint)``; EMA weights are loaded when present and ``use_ema``."""
    return diffusion_from_payload(
        load_checkpoint(path, component="diffusion"),
        use_ema=use_ema,
        observation_dim=observation_dim,
        action_dim=action_dim,
    )


def diffusion_from_payload(ckpt, *, use_ema=True, observation_dim=None, action_dim=None):
    """:func:`load_diffusion_checkpoint` of a payload already read (:func:`checked_payload`)."""
    hp = ckpt["hparams"]
    _check_dims(ckpt["path"], hp["layout"], observation_dim, action_dim)
    layout = TransitionLayout(**hp["layout"])
    den = dict(hp["denoiser"])
    denoiser = TemporalUnet(den.pop("transition_dim"), **den)
    model = TrajectoryDiffusion(
        denoiser,
        layout,
        num_steps=hp["num_steps"],
        beta_schedule=hp["beta_schedule"],
        prediction_type=hp["prediction_type"],
        clip_denoised=hp["clip_denoised"],
        start_relative=bool(hp.get("start_relative", False)),
    )
    state = ckpt["state"]
    _load_state(ckpt["path"], model, state["ema"] if use_ema and "ema" in state else state["model"])
    return model, ckpt["normalizers"], ckpt


def save_return_checkpoint(
    path,
    predictor: ReturnPredictor,
    *,
    target_loc: float,
    target_scale: float,
    normalization=None,
    extra=None,
):
    """Write J's checkpoint (weights, hyperparameters, normalization, ``extra``) atomically."""
    hparams = {
        **predictor.hparams,
        "target_loc": float(target_loc),
        "target_scale": float(target_scale),
    }
    return save_checkpoint(
        path,
        component="return",
        state={"model": predictor.state_dict()},
        hparams=hparams,
        normalization=normalization,
        extra=extra,
    )


def load_return_checkpoint(path, *, transition_dim=None, horizon=None):
    """Rebuild ``(predictor, (target_loc, target_scale), normalization, checkpoint)``."""
    return return_from_payload(
        load_checkpoint(path, component="return"), transition_dim=transition_dim, horizon=horizon
    )


def return_from_payload(ckpt, *, transition_dim=None, horizon=None):
    """:func:`load_return_checkpoint` of a payload already read (:func:`checked_payload`)."""
    hp = dict(ckpt["hparams"])
    for name, expected in (("transition_dim", transition_dim), ("horizon", horizon)):
        if expected is not None and hp[name] != expected:
            raise CheckpointError(
                f"{ckpt['path']}: checkpoint has {name}={hp[name]}, but {expected} was expected"
            )
    target = (hp.pop("target_loc"), hp.pop("target_scale"))
    predictor = ReturnPredictor(hp.pop("transition_dim"), hp.pop("horizon"), **hp)
    _load_state(ckpt["path"], predictor, ckpt["state"]["model"])
    return predictor, target, ckpt["normalizers"], ckpt


def save_dynamics_checkpoint(path, vae, *, normalization=None, extra=None):
    """Write a dynamics VAE's checkpoint (its kind, weights, hyperparameters, normalization, ``extra``) atomically."""
    hparams = {**vae.hparams, "kind": vae.kind}
    return save_checkpoint(
        path,
        component="dynamics",
        state={"model": vae.state_dict()},
        hparams=hparams,
        normalization=normalization,
        extra=extra,
    )


def load_dynamics_checkpoint(
    path, *, kind: str | None = None, observation_dim=None, action_dim=None
):
    """Rebuild ``(vae, normalization, checkpoint)``; ``kind`` (``"forward"``/``"inverse"``) is checked."""
    return dynamics_from_payload(
        load_checkpoint(path, component="dynamics"),
        kind=kind,
        observation_dim=observation_dim,
        action_dim=action_dim,
    )


def dynamics_from_payload(ckpt, *, kind=None, observation_dim=None, action_dim=None):
    """:func:`load_dynamics_checkpoint` of a payload already read (:func:`checked_payload`)."""
    hp = dict(ckpt["hparams"])
    if kind is not None and hp["kind"] != kind:
        raise CheckpointError(f"{ckpt['path']}: holds a {hp['kind']} dynamics VAE, expected {kind}")
    _check_dims(ckpt["path"], hp, observation_dim, action_dim)
    vae_kind = hp.pop("kind")
    hp["log_std_range"] = tuple(hp["log_std_range"])
    obs_dim, act_dim = hp.pop("observation_dim"), hp.pop("action_dim")
    cls = ForwardDynamicsVAE if vae_kind == "forward" else InverseDynamicsVAE
    vae = cls(obs_dim, act_dim, **hp)
    _load_state(ckpt["path"], vae, ckpt["state"]["model"])
    return vae, ckpt["normalizers"], ckpt


# ---------------------------------------------------------------------------
# A whole trained planner (the DADP app's run folder)

PLANNER_FILE = "planner.json"
SNAPSHOTS = "snapshots"  # checkpoints/snapshots/diffusion_<update>.pt: the EMA model along training


def snapshot_path(checkpoints, update: int) -> Path:
    """Where a run's diffusion snapshot at ``update`` lives: ``<checkpoints>/snapshots/diffusion_<update>.pt``
    (eight digits, so that names sort by update)."""
    return Path(checkpoints) / SNAPSHOTS / f"diffusion_{int(update):08d}.pt"


def snapshots_of(source) -> list[int]:
    """The update counts of a run's diffusion snapshots (``diffusion.snapshots`` of the app), sorted;
    ``source`` is the run folder or its ``checkpoints/``."""
    source = Path(source).expanduser()
    folder = source / "checkpoints" if (source / "checkpoints").is_dir() else source
    return sorted(int(p.stem.split("_")[1]) for p in (folder / SNAPSHOTS).glob("diffusion_*.pt"))


def check_named_planners(spec: PlannerSpec, named: Mapping[str, Mapping] | None) -> dict:
    """``{name: {"variant": ..., "changes": {...}}}`` checked against ``spec``: every variant known,
    every change a :class:`PlannerSpec` field, no name shadowing a variant. Returns plain dicts."""
    from torchrl_dadp.modules.guidance import VARIANTS

    out = {}
    for name, entry in (named or {}).items():
        check_file_name(name, "named planner")  # it names files and logger folders
        entry = dict(entry)
        if name in VARIANTS:
            raise ValueError(f"named planner {name!r}: the name of a variant; choose another name")
        variant = entry.pop("variant", None)
        if variant not in VARIANTS:
            raise ValueError(
                f"named planner {name!r}: variant {variant!r}; expected one of {list(VARIANTS)}"
            )
        changes = dict(entry.pop("changes", entry))
        try:
            spec.replace(**changes)
        except (TypeError, ValueError) as err:
            raise ValueError(f"named planner {name!r}: {err}") from err
        out[str(name)] = {"variant": variant, "changes": changes}
    return out


def named_planner(
    spec: PlannerSpec, named: Mapping[str, Mapping] | None, variant: str, **overrides
) -> tuple[PlannerSpec, str]:
    """``(settings, variant)`` of ``variant``: a named planner's variant and ``spec`` with its
    changes (``overrides`` on top), or ``spec`` with ``overrides`` and ``variant`` itself."""
    entry = (named or {}).get(variant)
    if entry is not None:
        overrides, variant = {**entry["changes"], **overrides}, entry["variant"]
    return spec.replace(**overrides), variant


def save_planner_spec(
    path,
    spec: PlannerSpec,
    *,
    training_horizon: int,
    variants: list[str] | None = None,
    named: Mapping[str, Mapping] | None = None,
) -> Path:
    """Write a run's planner settings (``checkpoints/planner.json``) atomically, as JSON.

    ``training_horizon`` is the window length the diffusion model was trained on;
    ``variants`` the planners the run evaluated; ``named`` planners beside them, each a variant
    with :class:`PlannerSpec` changes (``{"dadp-f-rollout": {"variant": "dadp-f", "changes":
    {"rollout": "track"}}}``), which :func:`load_planner` builds by name."""
    import json

    from torchrl_dadp._version import __version__

    payload = {
        "format_version": FORMAT_VERSION,
        "code_version": __version__,
        "planner": spec.to_dict(),
        "training_horizon": int(training_horizon),
        "variants": list(variants or []),
    }
    if named:
        payload["named"] = check_named_planners(spec, named)
    path = Path(path)
    with atomic_path(path, overwrite=True) as tmp:
        tmp.write_text(json.dumps(payload, indent=1) + "\n")
    return path


def _planner_folder(source, name: str = PLANNER_FILE) -> Path:
    source = Path(source).expanduser()
    for folder in (source / "checkpoints", source):
        if (folder / name).is_file():
            return folder
    raise FileNotFoundError(
        f"{source.resolve()}: no {name} there or in its checkpoints/ folder; expected the run "
        "folder of examples/dadp/dadp.py after its evaluation stage (or that folder's checkpoints/)"
    )


def planner_from_payload(
    origin,
    payload: Mapping,
    build,
    variant: str = "dadp-f",
    *,
    device: torch.device | str | None = None,
    action_spec=None,
    keys: Mapping | None = None,
    env=None,
    task: str | None = None,
    **overrides,
):
    """The planner ``variant`` of a planner settings ``payload`` (a ``planner.json``'s entries)
    over the components ``build()`` returns (:func:`build_components`' tuple), in eval mode on
    ``device``: the one function behind :func:`torchrl_dadp.load_planner` for run folders and
    pretrained bundles alike. ``origin`` names the source in errors; a named planner resolves to
    its variant and changes; ``overrides`` are :class:`PlannerSpec` changes."""
    import warnings

    from torchrl_dadp.modules.guidance import VARIANTS

    named = payload.get("named", {})
    if variant not in named and variant not in VARIANTS:
        raise ValueError(
            f"{origin}: no planner {variant!r}; expected a variant {list(VARIANTS)} or a named "
            f"planner of the run {sorted(named)}"
        )
    try:
        base = PlannerSpec.from_dict(payload["planner"])
        spec, variant = named_planner(base, named, variant, **overrides)
        training_horizon = int(payload["training_horizon"])
    except KeyError as err:
        raise CheckpointError(f"{origin}: planner settings without {err}") from err
    if spec.horizon != training_horizon:
        warnings.warn(
            f"load_planner: planning horizon {spec.horizon} differs from the training horizon "
            f"{training_horizon} of {origin} (the model saw windows of {training_horizon} steps)",
            UserWarning,
            stacklevel=3,
        )
    model, normalization, return_predictor, vaes = build()
    if env is not None:  # before the env's specs are used: one error naming both sizes
        from torchrl_dadp.modules.planner import check_env_sizes

        check_env_sizes(model.layout, env, goal_key=spec.goal_key, task=task, **dict(keys or {}))
        action_spec = env.action_spec if action_spec is None else action_spec
    planner = make_planner(
        spec,
        variant,
        model.eval(),
        normalization,
        return_predictor=None if return_predictor is None else return_predictor.eval(),
        vaes={k: v.eval() for k, v in vaes.items()},
        action_spec=action_spec,
        **dict(keys or {}),
    )
    planner.task = task
    return planner.to(torch.device("cpu") if device is None else device).eval()


def read_run_planner(source, *, tag: str = "", use_ema: bool = True, snapshot: int | None = None):
    """``(origin, payload, build)`` of a DADP run folder (or its ``checkpoints/``): the planner
    settings of evaluation ``tag`` and a function that builds its components, for
    :func:`planner_from_payload`. ``snapshot``: the diffusion model saved at that update count
    (:func:`snapshot_path`) instead of the finished one."""
    name = f"planner_{check_file_name(tag, 'tag')}.json" if tag else PLANNER_FILE
    folder = _planner_folder(source, name)
    payload = _read_planner_payload(folder / name, tag)
    files = {part: folder / f"{part}.pt" for part in ("diffusion", "return", "forward", "inverse")}
    if snapshot is not None:
        files["diffusion"] = snapshot_path(folder, snapshot)
        if not files["diffusion"].is_file():
            raise FileNotFoundError(
                f"{files['diffusion'].resolve()}: no snapshot at update {snapshot} (this run has "
                f"{snapshots_of(folder) or 'none'}; diffusion.snapshots of the app saves them)"
            )
    if not files["diffusion"].is_file():
        raise FileNotFoundError(
            f"{files['diffusion'].resolve()}: not found (the run's diffusion stage has not finished; "
            f"its snapshots: {snapshots_of(folder) or 'none'}, load_planner(..., snapshot=k))"
        )
    payloads = {part: load_checkpoint(f) for part, f in files.items() if f.is_file()}
    return folder.resolve(), payload, lambda: build_components(payloads, use_ema=use_ema)


def _read_planner_payload(path: Path, tag: str) -> dict:
    import json

    try:
        payload = json.loads(path.read_text())
        PlannerSpec.from_dict(payload["planner"])
        int(payload["training_horizon"])
    except FileNotFoundError as err:
        raise FileNotFoundError(f"{path.resolve()}: not found (eval.tag={tag!r})") from err
    except (ValueError, KeyError, TypeError) as err:
        raise CheckpointError(f"{path.resolve()}: not a planner settings file ({err})") from err
    return payload


def build_components(payloads: Mapping[str, dict], *, use_ema: bool = True):
    """``(diffusion model, normalization, J or None, {kind: VAE})`` from checked component payloads
    (``"diffusion"``, and ``"return"``, ``"forward"``, ``"inverse"`` when present)."""
    model, normalization, _ = diffusion_from_payload(payloads["diffusion"], use_ema=use_ema)
    layout = model.layout
    dims = {"observation_dim": layout.observation_dim, "action_dim": layout.action_dim}
    return_predictor = None
    if "return" in payloads:
        return_predictor, _, _, _ = return_from_payload(
            payloads["return"], transition_dim=layout.transition_dim
        )
    vaes = {
        kind: dynamics_from_payload(payloads[kind], kind=kind, **dims)[0]
        for kind in ("forward", "inverse")
        if kind in payloads
    }
    return model, normalization, return_predictor, vaes
