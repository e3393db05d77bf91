"""The dynamics VAEs' training stage (paper §3.4, App. C.3), shared by the DADP app and the
Table 4 script: i.i.d. transitions from the first part of the dataset, held-out MSE on the rest
every ``validation_interval`` updates, the best weights restored at the end."""

from __future__ import annotations

from torchrl.data import RandomSampler, TensorDictReplayBuffer, TensorStorage

from torchrl_dadp.objectives import dynamics_test_mse
from torchrl_dadp.trainers.hooks import BestValidationHook
from torchrl_dadp.trainers.trainer import make_offline_trainer

__all__ = [
    "dynamics_held_out",
    "dynamics_validation",
    "restored_report",
    "split_transitions",
    "train_dynamics_vae",
    "transition_buffer",
]


def split_transitions(data, fraction: float):
    """``(train, held_out)``: the last ``fraction`` of the transitions held out (App. C.3's split).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> train, held_out = split_transitions(TensorDict({"x": torch.arange(10)}, [10]), 0.2)
        >>> held_out["x"].tolist()
        [8, 9]
    """
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"dynamics.validation_fraction={fraction!r}: expected a number in (0, 1)")
    cut = int(round(data.shape[0] * (1.0 - fraction)))
    return data[:cut], data[cut:]


def transition_buffer(data) -> TensorDictReplayBuffer:
    """Single transitions of a loaded dataset (no copy), sampled i.i.d."""
    return TensorDictReplayBuffer(storage=TensorStorage(data), sampler=RandomSampler())


def dynamics_held_out(vae, held_out, normalization) -> dict:
    """Held-out MSE of the mean predictor in normalized and raw units, with its baseline (Table 4)."""
    was_training = vae.training
    vae.eval()
    try:
        return dynamics_test_mse(
            vae,
            held_out["observation"],
            held_out["action"],
            held_out["next", "observation"],
            normalization=normalization,
        )
    finally:
        vae.train(was_training)


def dynamics_validation(vae, held_out, normalization, *, interval: int):
    """The :class:`BestValidationHook` of a dynamics VAE: its held-out report every ``interval``
    updates (and at the last), keeping the weights of the lowest MSE."""
    return BestValidationHook(
        lambda: dynamics_held_out(vae, held_out, normalization), vae, interval=interval
    )


def restored_report(validation, held_out, normalization) -> dict:
    """After training: the best-by-validation weights restored into the VAE (App. C.3), and their
    held-out report with ``best_step``."""
    validation.restore()
    report = dynamics_held_out(validation.module, held_out, normalization)
    return {**report, "best_step": validation.best_step}


def train_dynamics_vae(
    loss,
    train,
    held_out,
    normalization,
    *,
    batch_size: int,
    steps: int,
    lr: float,
    validation_interval: int,
    **trainer_kwargs,
) -> dict:
    """Train the VAE of a :class:`~torchrl_dadp.objectives.DynamicsVAELoss` on ``train``
    transitions in TorchRL's Trainer (:func:`make_offline_trainer`, ``trainer_kwargs`` passed on:
    logger, save file, settings, ...), keep the weights of the best held-out MSE (evaluated every
    ``validation_interval`` updates and at the end) and restore them. Returns the restored VAE's
    held-out report (:func:`dynamics_held_out`) with ``best_step``."""
    validation = dynamics_validation(
        loss.vae, held_out, normalization, interval=validation_interval
    )
    trainer = make_offline_trainer(
        loss,
        transition_buffer(train),
        batch_size=batch_size,
        horizon=None,
        steps=steps,
        lr=lr,
        normalization=normalization,
        validation=validation,
        **trainer_kwargs,
    )
    trainer.train()
    return restored_report(validation, held_out, normalization)
