"""DADP's offline training inside TorchRL's :class:`~torchrl.trainers.Trainer`.

TorchRL 0.15 runs offline phases through its ``Trainer``
(``torchrl/trainers/algorithms/offline_to_online.py``): the collector slot
holds an iterable that drives the updates (``OfflinePretrainingCollector``),
batches come from a replay-buffer hook on ``process_optim_batch``, target
networks are updated on ``post_steps`` and evaluation runs as a hook. The
same anatomy here, for any of DADP's losses:

* :class:`OfflineUpdates` -- the collector stand-in: one empty batch per
  update round, so ``total_frames`` counts rounds and the Trainer's progress
  bar, logging intervals and checkpoint intervals count updates;
* :class:`WindowBatchHook` -- ``process_optim_batch``: trajectory windows from
  an :class:`~torchrl_dadp.data.OfflineReplayBuffer`, normalized;
* :class:`BestValidationHook` -- ``post_steps``: every ``interval`` rounds (and at
  the last), a held-out loss; the weights of the best evaluation are kept and
  restored at the end (the paper's best-by-validation VAEs, App. C.3);
* :class:`PlannerEvaluationHook` -- ``post_steps``: every ``interval`` rounds,
  build a planner from the current weights and evaluate it through TorchRL's
  ``Evaluator`` (:func:`~torchrl_dadp.envs.evaluate_policy`), logging the
  normalized score;
* :class:`SnapshotHook` -- ``post_steps``: at chosen update counts, save what the run has
  (the EMA model: the points of a compute curve from one training run);
* EMA: TorchRL's own ``TargetNetUpdaterHook(SoftUpdate(loss))``;
* checkpointing: the Trainer's own ``checkpoint=Checkpoint()`` +
  ``save_trainer_file`` (atomic, resumed by :func:`make_offline_trainer`).

Examples:
    >>> import torch
    >>> from torchrl_dadp.data import load_offline_dataset, LimitsNormalizer
    >>> from torchrl_dadp.modules import ForwardDynamicsVAE
    >>> from torchrl_dadp.objectives import DynamicsVAELoss
    >>> g = torch.Generator().manual_seed(0)
    >>> obs = torch.randn(200, 4, generator=g)
    >>> arrays = {"observations": obs.numpy(), "actions": torch.rand(200, 2, generator=g).numpy(),
    ...           "rewards": torch.zeros(200).numpy(), "terminals": torch.zeros(200).numpy(),
    ...           "timeouts": (torch.arange(200) % 50 == 49).numpy()}
    >>> rb = load_offline_dataset(arrays, horizon=4)
    >>> loss = DynamicsVAELoss(ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4))
    >>> trainer = make_offline_trainer(loss, rb, batch_size=8, horizon=4, steps=3, lr=1e-3,
    ...                                progress_bar=False)
    >>> trainer.train()
    >>> trainer._optim_count
    3
"""

from torchrl_dadp.trainers.dynamics import (
    dynamics_held_out,
    dynamics_validation,
    restored_report,
    split_transitions,
    train_dynamics_vae,
    transition_buffer,
)
from torchrl_dadp.trainers.hooks import (
    BestValidationHook,
    OfflineUpdates,
    PlannerEvaluationHook,
    SnapshotHook,
    WindowBatchHook,
)
from torchrl_dadp.trainers.resume import DistributedRNGState, RNGState, check_trainer_state
from torchrl_dadp.trainers.stages import (
    ResumableStage,
    architecture,
    check_reused,
    check_trained_on,
    data_statistics,
    settings_record,
)
from torchrl_dadp.trainers.steppers import OptimizerGroup, PerNetworkStepper, make_adam
from torchrl_dadp.trainers.trainer import make_offline_trainer

__all__ = [
    "DistributedRNGState",
    "RNGState",
    "OfflineUpdates",
    "WindowBatchHook",
    "PlannerEvaluationHook",
    "SnapshotHook",
    "BestValidationHook",
    "OptimizerGroup",
    "PerNetworkStepper",
    "make_offline_trainer",
    "make_adam",
    "check_trainer_state",
    "ResumableStage",
    "architecture",
    "check_reused",
    "check_trained_on",
    "data_statistics",
    "settings_record",
    "dynamics_held_out",
    "dynamics_validation",
    "restored_report",
    "split_transitions",
    "train_dynamics_vae",
    "transition_buffer",
]
