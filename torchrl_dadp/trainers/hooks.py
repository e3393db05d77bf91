"""The Trainer hooks of offline training: the update rounds (:class:`OfflineUpdates`), window
batches, planner evaluation, snapshots at chosen update counts and the best-validation weights."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.trainers import Trainer, TrainerHookBase

from torchrl_dadp.normalization import as_normalization

__all__ = [
    "BestValidationHook",
    "OfflineUpdates",
    "PlannerEvaluationHook",
    "SnapshotHook",
    "WindowBatchHook",
]


class OfflineUpdates:
    """Collector stand-in for offline training: ``total`` rounds, each an empty batch of one "frame".

    The Trainer's loop is ``for batch in collector: optim_steps(batch)``; the
    batches carry nothing (the data comes from :class:`WindowBatchHook`), they
    only pace the loop. The round counter is checkpointed, so a resumed
    Trainer continues where it stopped.
    """

    init_random_frames = 0

    def __init__(self, total: int):
        if total < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        self.total = int(total)
        self.completed = 0

    def __iter__(self) -> Iterator[TensorDictBase]:
        while self.completed < self.total:
            self.completed += 1
            yield TensorDict(batch_size=[1])

    def __len__(self) -> int:
        return self.total

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        """Seed torch's global RNG (the batches' sampling), as a collector's ``set_seed``."""
        torch.manual_seed(seed)
        return seed

    def update_policy_weights_(self, *args, **kwargs) -> None:
        """Nothing to synchronize: there is no acting policy during offline training."""

    def shutdown(self) -> None:
        """Nothing to release."""

    def state_dict(self) -> dict[str, Any]:
        """What the trainer checkpoint keeps of this hook (TorchRL's ``state_dict`` protocol)."""
        return {"completed": self.completed, "total": self.total}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (a resumed trainer)."""
        self.completed = int(state_dict["completed"])


class WindowBatchHook(TrainerHookBase):
    """``process_optim_batch``: a batch of normalized trajectory windows.

    Args:
        replay_buffer: an :class:`~torchrl_dadp.data.OfflineReplayBuffer` built with a
            ``horizon`` (its sampler returns whole windows).
        batch_size (int): windows per batch.
        horizon (int or None): window length (the buffer's sampler must use the same);
            ``None`` samples ``batch_size`` single transitions (a buffer built without a horizon,
            e.g. for TorchRL's IQL / CQL / TD3+BC losses).
        normalization (Normalization, optional): the normalization of the batches (a
            :class:`~torchrl_dadp.normalization.Normalization`, e.g. from
            :func:`~torchrl_dadp.data.fit_normalizers`, or a ``{field: normalizer}`` mapping),
            applied to each batch as a TorchRL transform on its own ``in_keys`` (e.g.
            observation and next observation, action), as a transform on a replay buffer
            would; an entry a batch lacks (the next observation of a plain window) is skipped.
        device: where the batch goes (defaults to where it is).
    """

    def __init__(
        self,
        replay_buffer,
        *,
        batch_size: int,
        horizon: int | None,
        normalization=None,
        device: torch.device | str | None = None,
    ):
        if batch_size < 1 or (horizon is not None and horizon < 1):
            raise ValueError(f"batch_size and horizon must be >= 1, got {batch_size}, {horizon}")
        self.replay_buffer = replay_buffer
        self.batch_size = batch_size
        self.horizon = horizon
        self.normalization = as_normalization(normalization)
        self.device = device
        self._transform = self.normalization.tolerant()

    def __call__(self, batch: TensorDictBase | None = None) -> TensorDictBase:
        if self.horizon is None:
            sample = self.replay_buffer.sample(self.batch_size)
        elif getattr(self.replay_buffer, "horizon", None) == self.horizon:  # counts windows
            sample = self.replay_buffer.sample(self.batch_size)
        else:  # a TorchRL buffer with a slice sampler: counts transitions
            sample = self.replay_buffer.sample(self.batch_size * self.horizon)
            if sample.batch_size != torch.Size([self.batch_size, self.horizon]):
                sample = sample.reshape(self.batch_size, self.horizon)
        sample = self._transform(sample)
        return sample.to(self.device) if self.device is not None else sample

    def state_dict(self) -> dict[str, Any]:
        """What the trainer checkpoint keeps of this hook (TorchRL's ``state_dict`` protocol)."""
        return {}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (a resumed trainer)."""
        pass

    def register(self, trainer: Trainer, name: str = "window_batch") -> None:
        trainer.register_op("process_optim_batch", self)
        trainer.register_module(name, self)


class PlannerEvaluationHook(TrainerHookBase):
    """``post_steps``: every ``interval`` rounds, evaluate a planner built from the current weights.

    Args:
        make_policy (callable): ``make_policy(trainer) -> policy`` (e.g. a
            :class:`~torchrl_dadp.modules.DADPPlanner` around the EMA model).
        env: the evaluation environment (reused; seeded per evaluation), evaluated with
            :func:`~torchrl_dadp.envs.evaluate_policy`; or a callable building one env, in
            which case all episodes run at once (:func:`~torchrl_dadp.envs.evaluate_batched`,
            one denoiser batch per replanning step).
        interval (int): rounds between evaluations.
        num_episodes, max_steps, score_name, seed: forwarded to the evaluation.
        name (str): the logged names, ``<name>/score`` and ``<name>/return``. Defaults to
            ``"evaluation"``; hooks evaluating several planners need distinct names.

    The summaries are kept in :attr:`history` (``[(round, summary)]``) and logged at the
    trainer's round count. Each evaluation runs on its own random stream: inside
    :func:`torch.random.fork_rng`, seeded with ``seed`` (so every evaluation, of any planner at any
    round, draws the same sampling noise, as the app's final evaluation does), which leaves the
    training's generator untouched: a run trains the same weights with or without this hook.
    """

    def __init__(
        self,
        make_policy: Callable[[Trainer], Any],
        env,
        *,
        interval: int,
        num_episodes: int,
        max_steps: int,
        score_name: str,
        seed: int = 0,
        name: str = "evaluation",
    ):
        if interval < 1:
            raise ValueError(f"interval must be >= 1, got {interval}")
        self.make_policy = make_policy
        self.env = env
        self.interval = interval
        self.num_episodes = num_episodes
        self.max_steps = max_steps
        self.score_name = score_name
        self.seed = seed
        self.name = name
        self.history: list[tuple[int, dict[str, float]]] = []
        self._trainer: Trainer | None = None

    def __call__(self) -> None:
        from torchrl_dadp.envs.evaluation import evaluate_batched, evaluate_policy

        trainer = self._trainer
        step = trainer.collected_frames
        if step % self.interval:
            return
        evaluate = evaluate_policy if hasattr(self.env, "rollout") else evaluate_batched
        cuda = {p.device for p in trainer.loss_module.parameters() if p.device.type == "cuda"}
        with torch.random.fork_rng(devices=sorted(cuda, key=str)):
            torch.manual_seed(self.seed)
            summary, _ = evaluate(
                self.env,
                self.make_policy(trainer),
                num_episodes=self.num_episodes,
                max_steps=self.max_steps,
                score_name=self.score_name,
                seed=self.seed,
            )
        self.history.append((step, summary))
        if trainer.logger is not None:
            trainer.logger.log_scalar(f"{self.name}/score", summary["score_mean"], step=step)
            trainer.logger.log_scalar(f"{self.name}/return", summary["return_mean"], step=step)

    def state_dict(self) -> dict[str, Any]:
        """What the trainer checkpoint keeps of this hook (TorchRL's ``state_dict`` protocol)."""
        return {"history": json.dumps(self.history)}  # a string: any checkpoint format keeps it

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (a resumed trainer)."""
        self.history = [(int(s), dict(v)) for s, v in json.loads(state_dict.get("history", "[]"))]

    def register(self, trainer: Trainer, name: str | None = None) -> None:
        self._trainer = trainer
        trainer.register_op("post_steps", self)
        trainer.register_module(name or f"planner_{self.name}".replace("/", "_"), self)


class SnapshotHook(TrainerHookBase):
    """``post_steps``: at each of ``updates`` (update counts), call ``save(update)`` once.

    A compute curve from one long training run: ``save`` writes what the run has at that count
    (e.g. the EMA diffusion model, :func:`~torchrl_dadp.checkpoints.save_diffusion_checkpoint`,
    under a name carrying the count), so every point of the curve is the model a run stopped
    there would have had. Saving reads the weights only: a run trains the same weights with or
    without this hook. A resumed trainer fires at the counts still ahead of it, and no count is
    lost to an interruption: the hook runs before the trainer saves its state at the same
    update, so a saved state never lies past a snapshot that was not written.

    Args:
        save (callable): ``save(update)``, called after update ``update``.
        updates (iterable of int): the update counts (each >= 1, distinct).

    Examples:
        >>> hook = SnapshotHook(print, [4, 2, 8])
        >>> hook.updates
        (2, 4, 8)
    """

    def __init__(self, save: Callable[[int], Any], updates):
        updates = [int(u) for u in updates]
        if any(u < 1 for u in updates) or len(set(updates)) != len(updates):
            raise ValueError(f"snapshot updates must be distinct counts >= 1, got {updates}")
        self.save = save
        self.updates = tuple(sorted(updates))
        self.saved: list[int] = []
        self._trainer: Trainer | None = None

    def __call__(self) -> None:
        step = self._trainer.collected_frames
        if step in self.updates:
            self.save(step)
            if step not in self.saved:
                self.saved.append(step)

    def state_dict(self) -> dict[str, Any]:
        """What the trainer checkpoint keeps of this hook (TorchRL's ``state_dict`` protocol)."""
        return {"saved": json.dumps(self.saved)}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (a resumed trainer)."""
        self.saved = [int(u) for u in json.loads(state_dict.get("saved", "[]"))]

    def register(self, trainer: Trainer, name: str = "snapshots") -> None:
        self._trainer = trainer
        trainer.register_op("post_steps", self)
        trainer.register_module(name, self)


class BestValidationHook(TrainerHookBase):
    """``post_steps``: a held-out loss every ``interval`` rounds and at the last; keeps the best weights.

    Args:
        metric (callable): ``metric() -> dict`` of floats, computed on held-out data with the
            current weights; ``key`` names the entry to minimize.
        module (nn.Module): whose ``state_dict`` is kept at the best evaluation.
        interval (int): rounds between evaluations.
        key (str): the entry of ``metric()`` that ranks evaluations. Defaults to ``"mse_normalized"``.

    Every float of ``metric()`` is logged as ``validation/<name>``. :meth:`restore` loads the best
    weights into ``module`` (``best_step``, ``best`` say which); the best weights and the
    history are part of the trainer's checkpoint, so a resumed stage keeps them.
    """

    def __init__(
        self,
        metric: Callable[[], Mapping[str, Any]],
        module: torch.nn.Module,
        *,
        interval: int,
        key: str = "mse_normalized",
    ):
        if interval < 1:
            raise ValueError(f"interval must be >= 1, got {interval}")
        self.metric, self.module, self.interval, self.key = metric, module, interval, key
        self.history: list[tuple[int, dict[str, Any]]] = []
        self.best = float("inf")
        self.best_step = -1
        self.best_state: dict[str, torch.Tensor] | None = None
        self._trainer: Trainer | None = None

    def __call__(self) -> None:
        trainer = self._trainer
        step = trainer.collected_frames
        if step % self.interval and step < trainer.total_frames:
            return
        values = dict(self.metric())
        if self.key not in values:
            raise KeyError(f"validation metric returned no {self.key!r} (got {sorted(values)})")
        self.history.append((step, values))
        if trainer.logger is not None:
            for name, value in values.items():
                if isinstance(value, (int, float)):
                    trainer.logger.log_scalar(f"validation/{name}", float(value), step=step)
        if float(values[self.key]) < self.best:
            self.best, self.best_step = float(values[self.key]), step
            self.best_state = {k: v.detach().clone() for k, v in self.module.state_dict().items()}

    def restore(self) -> None:
        """Load the best evaluated weights into the module (nothing when none was evaluated)."""
        if self.best_state is not None:
            self.module.load_state_dict(self.best_state)

    def state_dict(self) -> dict[str, Any]:
        """What the trainer checkpoint keeps of this hook (TorchRL's ``state_dict`` protocol)."""
        return {
            "history": json.dumps(self.history),
            "best": self.best,
            "best_step": self.best_step,
            "best_state": self.best_state or {},
        }

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (a resumed trainer)."""
        self.history = [(int(s), dict(v)) for s, v in json.loads(state_dict.get("history", "[]"))]
        self.best = float(state_dict.get("best", float("inf")))
        self.best_step = int(state_dict.get("best_step", -1))
        best_state = state_dict.get("best_state") or None
        self.best_state = None if best_state is None else dict(best_state)

    def register(self, trainer: Trainer, name: str = "validation") -> None:
        self._trainer = trainer
        trainer.register_op("post_steps", self)
        trainer.register_module(name, self)
