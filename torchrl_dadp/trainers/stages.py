"""Resumable stages: what the apps check before they skip or resume a stage.

A stage whose checkpoint exists is skipped and an interrupted one resumes from its trainer state,
so without checks a changed setting or another dataset of the same file name would be used
silently. :func:`check_reused` refuses a finished stage built with other settings,
:func:`check_trained_on` one trained on other data (by :func:`data_statistics`), and
:func:`settings_record` is what a trainer state is recorded with (checked by
:func:`~torchrl_dadp.trainers.check_trainer_state` before it resumes).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from torchrl_dadp.checkpoints import CheckpointError
from torchrl_dadp.modules import TrajectoryDiffusion

__all__ = ["architecture", "check_reused", "check_trained_on", "data_statistics", "settings_record"]


def architecture(module) -> dict:
    """A module's constructor arguments (and its denoiser's), flattened to dotted keys, tuples as lists."""
    hparams = dict(module.hparams)
    if isinstance(module, TrajectoryDiffusion):
        hparams["denoiser"] = module.denoiser.hparams
    flat = {}

    def walk(prefix, value):
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}{k}.", v)
        else:
            flat[prefix[:-1]] = list(value) if isinstance(value, tuple) else value

    walk("", hparams)
    return flat


def check_reused(path, loaded, wanted) -> None:
    """Refuse a finished stage's checkpoint built with other settings than the config's.

    Stages whose checkpoint exists are skipped, so without this check a changed
    architecture or diffusion process (``diffusion.prediction_type``, ``dim_mults``,
    ``dynamics.latent_dim``, ...) would be ignored silently. ``wanted`` is the module
    the config builds (``make_diffusion``, ``make_return_predictor``, ``make_vae``).
    """
    have, want = architecture(loaded), architecture(wanted)
    differ = [k for k in sorted(have.keys() | want.keys()) if have.get(k) != want.get(k)]
    if differ:
        shown = "; ".join(
            f"{k}={have.get(k)!r} there, {want.get(k)!r} in the config" for k in differ
        )
        raise CheckpointError(
            f"{Path(path).resolve()} was trained with other settings ({shown}): delete it to train this stage "
            "again, or use another run folder (hydra.run.dir=...)"
        )


def data_statistics(normalization, returns=None) -> dict:
    """What a trained stage saved of its training data, by name: each field normalizer's statistics
    and, for J (``returns``: the data's returns-to-go), its target's mean and std."""
    out = {}
    for field, norm in normalization.items():
        out[f"{field} normalizer ({norm.kind}) loc"] = norm.loc.detach().cpu().reshape(-1)
        out[f"{field} normalizer ({norm.kind}) scale"] = norm.scale.detach().cpu().reshape(-1)
    if returns is not None:
        out["J's return target (mean, std)"] = torch.tensor(returns, dtype=torch.float64)
    return out


def check_trained_on(path, saved: dict, fitted: dict, dataset) -> None:
    """Refuse a finished stage trained on other data than ``dataset``.

    A stage whose checkpoint exists is skipped, so without this check a stage trained on an
    earlier file of the same name (other actors, another size) would be reused silently.
    ``saved`` and ``fitted`` are :func:`data_statistics` of the checkpoint and of today's data.
    """
    for name, want in fitted.items():
        have = saved.get(name)
        if have is None or have.shape != want.shape:
            detail = f"no {name} there" if have is None else f"{name} of shape {list(have.shape)}"
        elif not torch.allclose(have.double(), want.double(), rtol=1e-5, atol=1e-7):
            i = int((have.double() - want.double()).abs().argmax())
            detail = f"{name}[{i}] {float(have[i]):.6g} there, {float(want[i]):.6g} now"
        else:
            continue
        raise CheckpointError(
            f"{Path(path).resolve()} was trained on other data than {dataset} ({detail}): delete "
            "it to train this stage again, or use another run folder (hydra.run.dir=...)"
        )


def settings_record(
    sections: Mapping[str, Any], data: Mapping[str, Any], env: Mapping[str, Any], digest: str
) -> dict:
    """What a trainer state depends on: the stage's settings (``sections``, merged), the data's
    settings with the transitions' ``digest`` (:meth:`~torchrl_dadp.data.OfflineReplayBuffer.digest`;
    ``cache``, where the file lives, left out) and the task (``env``). Plain dicts (an app's
    config sections resolved)."""
    data = dict(data)
    data.pop("cache", None)  # where the generated file lives, not what it holds
    data["digest"] = digest
    return {**sections, "data": data, "env": dict(env)}
