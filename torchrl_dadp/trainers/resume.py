"""Resuming a trainer: the settings record beside its state file, checked on resume, and the
RNG state saved with it (:class:`RNGState`)."""

from __future__ import annotations

import json
import pathlib
from collections.abc import Mapping
from typing import Any

import torch
from torchrl.trainers import Trainer, TrainerHookBase

__all__ = ["RNGState", "check_trainer_state"]

_UNCHECKED = ("steps", "config.steps")  # what a resumed trainer may change (train longer)


def _flat(entries: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested settings as dotted keys; tuples as lists, other non-JSON values as strings."""
    out = {}
    for key, value in entries.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{name}."))
        elif isinstance(value, (list, tuple)):
            out[name] = [v if isinstance(v, (int, float, str, bool)) else str(v) for v in value]
        elif value is None or isinstance(value, (int, float, str, bool)):
            out[name] = value
        else:
            out[name] = str(value)
    return out


def _record_path(save_file: pathlib.Path) -> pathlib.Path:
    return save_file.with_name(f"{save_file.name}.settings.json")


def check_trainer_state(
    save_file, settings: Mapping[str, Any] | None = None, shapes: Mapping[str, list] | None = None
) -> None:
    """Refuse to resume trainer state saved with other settings than these.

    ``save_file`` is a trainer's state (:func:`make_offline_trainer`'s ``save_file``), next to
    which ``<save_file>.settings.json`` records what it was saved with: ``settings`` (nested
    dicts allowed; ``steps`` may change, to train longer) and the ``shapes`` of the loss
    module's entries. Nothing is checked when there is no state. Raises a
    :class:`~torchrl_dadp.checkpoints.CheckpointError` naming the folder and every setting that
    differs (a state without a record, from an older version, is refused too).
    """
    from torchrl_dadp.checkpoints import CheckpointError

    save_file = pathlib.Path(save_file)
    if not save_file.exists():
        return
    advice = "delete it to train from the start, or use another run folder (hydra.run.dir=...)"
    record_path = _record_path(save_file)
    try:
        have = json.loads(record_path.read_text())
    except (OSError, ValueError) as err:
        raise CheckpointError(
            f"{save_file.resolve()}: trainer state without a readable record of its settings "
            f"({record_path.name}: {type(err).__name__}); {advice}"
        ) from err
    differ = []
    if settings is not None:
        want, old = _flat(settings), have.get("settings", {})
        for key in sorted(want):  # the settings given (a caller may check a part of them)
            if key not in _UNCHECKED and want.get(key) != old.get(key):
                differ.append(f"{key}={old.get(key)!r} there, {want.get(key)!r} now")
    if shapes is not None:
        old = have.get("shapes", {})
        for key in sorted(shapes.keys() | old.keys()):
            if list(shapes.get(key, [])) != list(old.get(key, [])) or (key in shapes) != (
                key in old
            ):
                differ.append(
                    f"{key} of shape {old.get(key, 'absent')} there, {shapes.get(key, 'absent')} now"
                )
    if differ:
        shown = "; ".join(differ[:8]) + (f"; and {len(differ) - 8} more" if len(differ) > 8 else "")
        raise CheckpointError(
            f"{save_file.resolve()} holds trainer state saved with other settings ({shown}): {advice}"
        )


def _write_record(save_file: pathlib.Path, settings: Mapping[str, Any], shapes: Mapping) -> None:
    from torchrl_dadp.files import atomic_path

    with atomic_path(_record_path(save_file), overwrite=True) as tmp:
        tmp.write_text(json.dumps({"settings": _flat(settings), "shapes": dict(shapes)}, indent=1))


class RNGState(TrainerHookBase):
    """Checkpoints the global RNG states (torch CPU, CUDA when present, NumPy, Python).

    Registered as a trainer module, it makes a resumed run draw the same
    batches and noise as an uninterrupted one: with the optimizer, the EMA and
    the round counter restored too, the final weights are bitwise equal on CPU.
    """

    def state_dict(self) -> dict[str, Any]:
        """The RNG states to checkpoint (TorchRL's ``state_dict`` protocol)."""
        import random

        import numpy as np

        state = {
            "torch": torch.get_rng_state(),
            "numpy": torch.as_tensor(np.random.get_state()[1].astype("int64")),
            "numpy_pos": int(np.random.get_state()[2]),
            "python": repr(random.getstate()),
        }
        if torch.cuda.is_available():
            state["cuda"] = torch.stack(torch.cuda.get_rng_state_all())
        return state

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore the RNG states of :meth:`state_dict` (a resumed trainer)."""
        import ast
        import random

        import numpy as np

        torch.set_rng_state(torch.as_tensor(state_dict["torch"], dtype=torch.uint8))
        keys = np.asarray(state_dict["numpy"], dtype=np.int64).astype(np.uint32)
        np.random.set_state(("MT19937", keys, int(state_dict["numpy_pos"]), 0, 0.0))
        random.setstate(ast.literal_eval(state_dict["python"]))
        if "cuda" in state_dict and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(
                list(torch.as_tensor(state_dict["cuda"], dtype=torch.uint8))
            )

    def register(self, trainer: Trainer, name: str = "rng") -> None:
        trainer.register_module(name, self)


class DistributedRNGState(RNGState):
    """:class:`RNGState` of every process of a ``torch.distributed`` group in one checkpoint.

    Each rank draws its own windows and noise (seeded differently), so a resumed DDP run needs
    each rank's streams back. ``state_dict`` gathers them (a collective: every rank calls it at
    the same save; rank 0 writes the file) and ``load_state_dict`` restores this rank's.
    TorchRL's trainer restores its own global RNG component (rank 0's, the one process that
    wrote it) after every module: :meth:`restore` sets this rank's streams again after
    ``load_from_file``."""

    _loaded: Mapping[str, Any] | None = None

    def restore(self) -> None:
        """This rank's RNG streams of the last :meth:`load_state_dict` (after TorchRL's own)."""
        if self._loaded is not None:
            super().load_state_dict(self._loaded)

    def state_dict(self) -> dict[str, Any]:
        """The RNG states to checkpoint (TorchRL's ``state_dict`` protocol)."""
        import torch.distributed as dist

        states = [None] * dist.get_world_size()
        dist.all_gather_object(states, super().state_dict())
        return {f"rank{rank}": state for rank, state in enumerate(states)}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore the RNG states of :meth:`state_dict` (a resumed trainer)."""
        import torch.distributed as dist

        key = f"rank{dist.get_rank()}"
        if key not in state_dict:
            from torchrl_dadp.checkpoints import CheckpointError

            raise CheckpointError(
                f"the trainer state holds the RNG states of {sorted(state_dict)}, not of {key}: "
                f"it was saved by a run of another world size (this one: {dist.get_world_size()})"
            )
        self._loaded = state_dict[key]
        super().load_state_dict(self._loaded)
