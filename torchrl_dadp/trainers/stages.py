"""Resumable stages: an app's training run as stages that are skipped when done, resumed when
interrupted, and checked before either.

:class:`ResumableStage` is one stage in a run folder: its component checkpoint (``<name>.pt``,
written when the stage finishes) and, while it trains, TorchRL's trainer state
(``<name>_trainer``, saved every few updates by :func:`~torchrl_dadp.trainers.make_offline_trainer`
and resumed from). A stage whose checkpoint exists is skipped and an interrupted one resumes, so
without checks a changed setting or another dataset of the same file name would be used
silently: :func:`check_reused` refuses a finished stage built with other settings,
:func:`check_trained_on` one trained on other data (by :func:`data_statistics`), and
:func:`settings_record` is what a trainer state is recorded with (checked by
:func:`~torchrl_dadp.trainers.check_trainer_state` before it resumes).
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from torchrl_dadp.checkpoints import CheckpointError
from torchrl_dadp.files import check_file_name
from torchrl_dadp.modules import TrajectoryDiffusion
from torchrl_dadp.trainers.resume import _record_path, check_trainer_state
from torchrl_dadp.trainers.trainer import make_offline_trainer

__all__ = [
    "ResumableStage",
    "architecture",
    "check_reused",
    "check_trained_on",
    "data_statistics",
    "settings_record",
]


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


class ResumableStage:
    """One training stage of a run: skipped when finished, resumed when interrupted.

    Args:
        folder: where the stage's files live (e.g. the run's ``checkpoints/``).
        name (str): the stage, naming its files: ``<name>.pt`` (the component checkpoint the
            app writes when the stage is done), ``<name>_trainer`` (the trainer state while it
            trains) and ``<name>_trainer.settings.json`` (what that state was saved with).

    Keyword Args:
        settings (dict): what the trainer state depends on (:func:`settings_record`): a state
            saved with other settings is refused before it resumes.
        title (str, optional): the stage's name in the log and on its progress bar.
        log (logging.Logger, optional): where :meth:`announce` and :meth:`train` write.

    Examples:
        >>> import tempfile
        >>> stage = ResumableStage(tempfile.mkdtemp(), "forward", settings={"lr": 1e-3})
        >>> stage.status
        'new'
        >>> stage.checkpoint.name, stage.trainer_state.name
        ('forward.pt', 'forward_trainer')
    """

    def __init__(
        self,
        folder,
        name: str,
        *,
        settings: Mapping[str, Any],
        title: str | None = None,
        log: logging.Logger | None = None,
    ):
        self.folder, self.name = Path(folder), check_file_name(name, "stage name")
        self.settings = dict(settings)
        self.title = title or name
        self.log = log or logging.getLogger(__name__)

    @property
    def checkpoint(self) -> Path:
        """The stage's finished checkpoint file."""
        return self.folder / f"{self.name}.pt"

    @property
    def trainer_state(self) -> Path:
        """The folder of the stage's trainer state (resumed when it exists)."""
        return self.folder / f"{self.name}_trainer"

    @property
    def finished(self) -> bool:
        """Whether the stage's checkpoint exists."""
        return self.checkpoint.exists()

    @property
    def status(self) -> str:
        """``"finished"`` (its checkpoint exists), ``"interrupted"`` (a trainer state exists) or
        ``"new"``."""
        if self.finished:
            return "finished"
        return "interrupted" if self.trainer_state.exists() else "new"

    def announce(self) -> str:
        """Log one line (skipped, resuming, or training) and return :attr:`status`."""
        status = self.status
        if status == "finished":
            self.log.info(f"{self.title}: {self.checkpoint} exists, skipped")
        elif status == "interrupted":
            self.log.info(f"{self.title}: resuming from the trainer state in {self.trainer_state}")
        else:
            self.log.info(f"{self.title}: training")
        return status

    def check(
        self,
        *,
        load: Callable[[Path], tuple[Any, dict]] | None = None,
        build: Callable[[], Any] | None = None,
        today: Callable[[], dict] | None = None,
        dataset: str | None = None,
    ) -> None:
        """Refuse, before anything trains, what this stage would reuse from other settings.

        A finished stage: ``load(checkpoint) -> (module, saved data_statistics)`` is compared
        with the module the config builds (``build()``, :func:`check_reused`) and today's data
        (``today()``, :func:`check_trained_on`, ``dataset`` naming it). An interrupted stage: its
        trainer state's record against ``settings`` (:func:`check_trainer_state`). A write of
        the checkpoint killed mid-way leaves a hidden temporary beside it: it is dropped."""
        for partial in self.folder.glob(f".{self.checkpoint.name}.*.tmp"):
            partial.unlink(missing_ok=True)
        if self.finished and load is not None:
            module, saved = load(self.checkpoint)
            if build is not None:
                check_reused(self.checkpoint, module, build())
            if today is not None:
                check_trained_on(self.checkpoint, saved, today(), dataset)
        check_trainer_state(self.trainer_state, {"config": self.settings})

    def train(self, loss, replay_buffer, **trainer_kwargs):
        """Train ``loss`` in :func:`~torchrl_dadp.trainers.make_offline_trainer` (the keywords
        passed on), its state saved under :attr:`trainer_state` and resumed from there; returns
        the trainer."""
        trainer = make_offline_trainer(
            loss,
            replay_buffer,
            save_file=self.trainer_state,
            settings=self.settings,
            progress_desc=self.title,
            **trainer_kwargs,
        )
        if trainer.collected_frames:
            self.log.info(
                f"{self.title}: resumed at update {trainer.collected_frames} of "
                f"{trainer.total_frames}"
            )
        trainer.train()
        return trainer

    def finish(self) -> None:
        """Drop the trainer state once the component checkpoint is written."""
        shutil.rmtree(self.trainer_state, ignore_errors=True)
        _record_path(self.trainer_state).unlink(missing_ok=True)
