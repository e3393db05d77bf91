"""TorchRL's ``Trainer`` for DADP's offline stages: :func:`make_offline_trainer`."""

from __future__ import annotations

import os
import pathlib
import shutil
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torchrl.checkpoint import Checkpoint
from torchrl.trainers import Trainer

from torchrl_dadp.files import _fsync, sync_tree
from torchrl_dadp.trainers.hooks import (
    BestValidationHook,
    OfflineUpdates,
    PlannerEvaluationHook,
    WindowBatchHook,
)
from torchrl_dadp.trainers.resume import (
    DistributedRNGState,
    RNGState,
    _write_record,
    check_trainer_state,
)
from torchrl_dadp.trainers.steppers import (
    OptimizerGroup,
    PerNetworkStepper,
    _OfflineStepper,
    make_adam,
)

__all__ = ["make_offline_trainer"]


def _recover_interrupted_save(save_file: pathlib.Path) -> None:
    """Leave ``save_file`` holding the last complete trainer state after a killed save.

    TorchRL's ``Checkpoint`` stages a save in ``.<name>.stage-*`` (a kill there leaves the last
    state in place: the staging folder is dropped), then moves the last state aside to
    ``.<name>.backup-*`` and the new one into its place: a kill between the two renames leaves
    no state under the name, and the backup is put back."""
    parent, name = save_file.parent, save_file.name
    backups = sorted(parent.glob(f".{name}.backup-*"), key=lambda p: p.stat().st_mtime)
    if backups and not (save_file.exists() or save_file.is_symlink()):
        os.replace(backups.pop(), save_file)
    for stale in [*parent.glob(f".{name}.stage-*"), *parent.glob(f".{name}.archive-*"), *backups]:
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
        else:
            stale.unlink(missing_ok=True)


class _SyncedCheckpoint(Checkpoint):
    """TorchRL's ``Checkpoint`` whose staged state is flushed to disk, every file and folder,
    before it takes the state's name, and the run folder's entry after: a crash never leaves a
    published trainer state with unwritten files."""

    @staticmethod
    def _publish_path(source: pathlib.Path, destination: pathlib.Path) -> None:
        sync_tree(source)
        Checkpoint._publish_path(source, destination)
        _fsync(destination.parent, directory=True)


# what a trainer state holds: JSON (manifest, records, metadata) and raw tensor files
_STATE_SUFFIXES = (".json", ".memmap")


def refuse_linked_state(save_file: pathlib.Path) -> None:
    """Refuse a trainer state that is a link (a dangling one too): its files would be read and
    written wherever it points. A :class:`~torchrl_dadp.checkpoints.CheckpointError` naming it."""
    from torchrl_dadp.checkpoints import CheckpointError

    if save_file.is_symlink():
        raise CheckpointError(
            f"{save_file.absolute()}: a trainer state that is a link (to "
            f"{save_file.resolve()}); a state is a folder of the run itself: delete the link to "
            "train from the start, or use another run folder"
        )


def refuse_code_in_state(save_file: pathlib.Path) -> None:
    """Refuse a trainer state that holds anything but JSON and raw tensors.

    TorchRL's loader reads a component's non-tensor entries from an ``other.pickle`` with
    :mod:`pickle` when there is one (tensordict's default), which runs whatever code the file
    names: a run folder from elsewhere could run code on resume. This trainer never writes one
    (nor an archive, a ``.pt`` or a link), so any such file is refused before anything is read,
    as a :class:`~torchrl_dadp.checkpoints.CheckpointError` naming it."""
    from torchrl_dadp.checkpoints import CheckpointError

    if not save_file.is_dir():
        raise CheckpointError(
            f"{save_file.resolve()}: a trainer state is a folder (TorchRL's Checkpoint), found a "
            "file; delete it to train from the start, or use another run folder"
        )
    for path in sorted(save_file.rglob("*")):
        if path.is_symlink() or (path.is_file() and path.suffix not in _STATE_SUFFIXES):
            kind = "a link" if path.is_symlink() else "a file that is neither JSON nor a tensor"
            raise CheckpointError(
                f"{path.absolute()}: {kind} in a trainer "
                "state (pickled entries can run code when loaded, and are refused); delete "
                f"{save_file.resolve()} to train from the start, or use another run folder"
            )


class _OfflineTrainer(Trainer):
    """TorchRL's ``Trainer`` whose progress bar keeps a name (the stage) before its metrics."""

    progress_desc: str | None = None
    # DDP with a trainer state: this process's rank and the RNG hook whose state_dict gathers
    # every rank's (rank 0 alone writes the file; the others join the gather)
    ddp_rank: int | None = None
    rng_state: RNGState | None = None

    def _save_trainer(self) -> None:
        if self.ddp_rank not in (None, 0):
            self.rng_state.state_dict()  # this rank's part of the collective; rank 0 writes
            return
        super()._save_trainer()

    def _pbar_description(self) -> None:
        """One bar per stage: the stage's name, then the metrics TorchRL shows (``log_pbar``).

        TorchRL's own version sets the metrics alone, with a refresh, so each update drew an
        unnamed twin of the bar in a log file."""
        if not self.progress_bar:
            return
        metrics = ", ".join(
            f"{key}: {value:{'' if isinstance(value, int) else '4.4f'}}"
            for key, value in sorted(self._pbar_str.items())
        )
        if self.progress_desc:
            metrics = self.progress_desc + (f" ({metrics})" if metrics else "")
        self._pbar.set_description(metrics)


def make_offline_trainer(
    loss,
    replay_buffer,
    *,
    batch_size: int,
    horizon: int | None,
    steps: int,
    lr: float,
    normalization=None,
    target_updater=None,
    logger=None,
    log_interval: int = 50,
    save_file: str | pathlib.Path | None = None,
    save_interval: int = 1000,
    evaluation: PlannerEvaluationHook | Sequence[PlannerEvaluationHook] | None = None,
    validation: BestValidationHook | None = None,
    optimizer_groups: Sequence[OptimizerGroup] | None = None,
    target_every: int = 1,
    clip_norm: float | None = None,
    gradient_accumulate_every: int = 1,
    autocast_dtype: torch.dtype | None = None,
    progress_bar: bool = True,
    ddp: bool = False,
    device: torch.device | str | None = None,
    settings: Mapping[str, Any] | None = None,
    progress_desc: str | None = None,
) -> Trainer:
    """A TorchRL ``Trainer`` running ``steps`` Adam updates of ``loss`` on windows of ``replay_buffer``.

    ``target_updater`` (e.g. ``SoftUpdate(loss, eps=0.995)``, the diffusion
    model's EMA) is stepped after every update. With ``save_file`` the whole
    trainer state (loss module incl. EMA, optimizer, round counter) is saved
    every ``save_interval`` updates and at the end, through
    :class:`torchrl.checkpoint.Checkpoint` (staged, then published atomically),
    together with the RNG states (:class:`RNGState`); when the file already
    exists the trainer resumes from it, so ``trainer.train()`` after an
    interruption (even SIGKILL) runs only the remaining updates and ends with
    the weights an uninterrupted run would have. ``clip_norm`` clips the
    gradient norm.

    ``gradient_accumulate_every=k`` (Diffuser's trainer: 2) accumulates the
    gradients of ``k`` batches of ``batch_size`` before each Adam update (an
    effective batch of ``k * batch_size``), through TorchRL's
    ``MixedPrecisionOptimizationStepper``; ``steps`` still counts updates, and the
    target updater and the hooks run once per update. ``autocast_dtype`` (e.g.
    ``torch.bfloat16``) runs the forward passes under ``torch.autocast`` of the
    loss's device type (``None``: full precision). A target updater with a
    ``state_dict`` (e.g. :class:`~torchrl_dadp.objectives.DiffuserEMA`'s update
    counter) is checkpointed with the trainer.

    ``ddp=True`` (inside ``torchrun``, after ``torch.distributed.init_process_group``)
    wraps the loss in PyTorch's ``DistributedDataParallel``: every process samples
    its own windows (seed each rank differently), gradients are averaged across
    processes, so the weights stay identical and the effective batch is
    ``world_size * batch_size``; only rank 0 logs. With ``save_file`` rank 0 writes the trainer
    state, with every rank's RNG states (:class:`DistributedRNGState`), and every rank resumes
    from it: a DDP run killed and started again under ``torchrun`` ends with the weights of one
    never interrupted.

    ``settings`` (e.g. the app's config of the stage) is recorded with the saved state, with
    this call's hyperparameters and the shapes of the loss module's entries; resuming a state
    saved with other settings raises a :class:`~torchrl_dadp.checkpoints.CheckpointError`
    naming each difference (:func:`check_trainer_state`) instead of a shape traceback.
    ``progress_desc`` names the progress bar (e.g. the stage).
    ``optimizer_groups`` replaces the single Adam (and ``lr``) by one optimizer per network
    (:class:`PerNetworkStepper`); ``target_updater`` is then stepped every ``target_every``
    updates by the stepper (TD3+BC's delayed target update).

    ``validation`` (a :class:`BestValidationHook`) evaluates held-out data along training and
    keeps the best weights; call its ``restore()`` after ``train()``.
    ``device``: where the batches go (the loss's device; the buffer stays where it is).
    """
    from torchrl.trainers import TargetNetUpdaterHook

    if not isinstance(gradient_accumulate_every, int) or gradient_accumulate_every < 1:
        raise ValueError(
            f"gradient_accumulate_every must be an int >= 1, got {gradient_accumulate_every!r}"
        )
    params = [p for p in loss.parameters() if p.requires_grad]
    if optimizer_groups is not None:
        if gradient_accumulate_every != 1 or autocast_dtype is not None:
            raise ValueError(
                "optimizer_groups do not combine with gradient accumulation or autocast"
            )
        optimizer = None
        stepper = PerNetworkStepper(
            optimizer_groups,
            target_updater=target_updater,
            target_every=target_every,
            clip_norm=clip_norm,
        )
    else:
        optimizer = make_adam(params, lr=lr)
        stepper = _OfflineStepper(
            optimizer,
            mixed_precision=autocast_dtype is not None,
            autocast_dtype=autocast_dtype or torch.bfloat16,
            gradient_accumulation_steps=gradient_accumulate_every,
            clip_norm=clip_norm,
            device_type=(params[0].device.type if params else "cpu"),
        )
    save_file = None if save_file is None else pathlib.Path(save_file)
    module = loss
    if ddp:
        import torch.distributed as dist
        from torch.nn.parallel import DistributedDataParallel

        if not dist.is_initialized():
            raise RuntimeError(
                "ddp=True needs torch.distributed.init_process_group() first (run under torchrun)"
            )
        module = DistributedDataParallel(loss)
        if dist.get_rank() != 0:
            logger, progress_bar = None, False
    trainer = _OfflineTrainer(
        collector=OfflineUpdates(steps),
        total_frames=steps,
        frame_skip=1,
        optim_steps_per_batch=gradient_accumulate_every,
        loss_module=module,
        optimizer=optimizer,
        optimization_stepper=stepper,
        logger=logger,
        progress_bar=progress_bar,
        save_trainer_interval=save_interval,
        log_interval=log_interval,
        save_trainer_file=save_file,
        checkpoint=_SyncedCheckpoint() if save_file is not None else None,
    )
    trainer.progress_desc = progress_desc
    if progress_desc and trainer.progress_bar:  # named from the first frame
        trainer.register_op("setup", lambda: trainer._pbar.set_description(progress_desc))
    WindowBatchHook(
        replay_buffer,
        batch_size=batch_size,
        horizon=horizon,
        normalization=normalization,
        device=device,
    ).register(trainer)
    if target_updater is not None:
        if optimizer_groups is None:  # a PerNetworkStepper steps it on its own schedule
            TargetNetUpdaterHook(target_updater).register(trainer, name="ema")
        trainer.register_module("ema_schedule", target_updater)
    hooks = [] if evaluation is None else [evaluation] if callable(evaluation) else evaluation
    for hook in hooks:
        hook.register(trainer)
    if validation is not None:
        validation.register(trainer)
    if save_file is not None:
        rank = None
        if ddp:
            import torch.distributed as dist

            rank = dist.get_rank()
        trainer.ddp_rank = rank
        trainer.rng_state = DistributedRNGState() if ddp else RNGState()
        trainer.rng_state.register(trainer)
        refuse_linked_state(save_file)  # before anything reads through it
        if rank:  # rank 0 recovers an interrupted save and records the settings first
            dist.barrier()
        else:
            _recover_interrupted_save(save_file)
        # the state there must come from the same settings and loss (check_trainer_state)
        record = {
            "batch_size": batch_size,
            "horizon": horizon,
            "lr": lr,
            "steps": steps,
            "gradient_accumulate_every": gradient_accumulate_every,
            "autocast_dtype": None if autocast_dtype is None else str(autocast_dtype),
            "target_every": target_every,
            "clip_norm": clip_norm,
            "config": dict(settings or {}),
        }
        shapes = {
            k: list(v.shape) for k, v in loss.state_dict().items() if isinstance(v, torch.Tensor)
        }
        check_trainer_state(save_file, record, shapes)
        if not rank:
            _write_record(save_file, record, shapes)
        if rank == 0:
            dist.barrier()
        if save_file.exists():  # a link, dangling or not, was refused above
            refuse_code_in_state(save_file)
            try:
                trainer.load_from_file(save_file)
            except (RuntimeError, KeyError, ValueError) as err:
                from torchrl_dadp.checkpoints import CheckpointError

                raise CheckpointError(
                    f"{save_file.resolve()}: the trainer state there does not fit this trainer "
                    f"({type(err).__name__}: {str(err).splitlines()[0][:200]}); delete it to train "
                    "from the start, or use another run folder"
                ) from err
            if ddp:
                trainer.rng_state.restore()  # each rank its own streams, not rank 0's
    return trainer
