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

from __future__ import annotations

import json
import pathlib
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.trainers import Trainer, TrainerHookBase
from torchrl.trainers.trainers import MixedPrecisionOptimizationStepper, OptimizationStepper

__all__ = [
    "RNGState",
    "OfflineUpdates",
    "WindowBatchHook",
    "PlannerEvaluationHook",
    "BestValidationHook",
    "OptimizerGroup",
    "PerNetworkStepper",
    "make_offline_trainer",
    "make_adam",
    "check_trainer_state",
]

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


def make_adam(params, lr: float) -> torch.optim.Adam:
    """Adam with PyTorch's fused kernel wherever it runs (every parameter a float tensor on CPU or CUDA).

    The fused CPU kernel updates the 3.96M parameters of the paper's U-Net in
    about a quarter of the time of the default ``foreach`` implementation
    (``python benchmarks/bench_models.py`` prints both); the update rule is the same.

    Examples:
        >>> opt = make_adam(torch.nn.Linear(3, 2).parameters(), lr=1e-3)
        >>> opt.defaults["fused"]
        True
    """
    params = list(params)
    fused = bool(params) and all(
        p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in params
    )
    return torch.optim.Adam(params, lr=lr, fused=fused or None)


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
        torch.manual_seed(seed)
        return seed

    def update_policy_weights_(self, *args, **kwargs) -> None:
        """Nothing to synchronize: there is no acting policy during offline training."""

    def shutdown(self) -> None:
        """Nothing to release."""

    def state_dict(self) -> dict[str, Any]:
        return {"completed": self.completed, "total": self.total}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        self.completed = int(state_dict["completed"])


class RNGState(TrainerHookBase):
    """Checkpoints the global RNG states (torch CPU, CUDA when present, NumPy, Python).

    Registered as a trainer module, it makes a resumed run draw the same
    batches and noise as an uninterrupted one: with the optimizer, the EMA and
    the round counter restored too, the final weights are bitwise equal on CPU.
    """

    def state_dict(self) -> dict[str, Any]:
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


class WindowBatchHook(TrainerHookBase):
    """``process_optim_batch``: a batch of normalized trajectory windows.

    Args:
        replay_buffer: an :class:`~torchrl_dadp.data.OfflineReplayBuffer` built with a
            ``horizon`` (its sampler returns whole windows).
        batch_size (int): windows per batch.
        horizon (int or None): window length (the buffer's sampler must use the same);
            ``None`` samples ``batch_size`` single transitions (a buffer built without a horizon,
            e.g. for TorchRL's IQL / CQL / TD3+BC losses).
        normalizers (dict, optional): ``{"observation": ..., "action": ...}``: the normalizer
            transforms (:class:`~torchrl_dadp.data.LimitsNormalizer`, ...), applied to each batch
            as TorchRL transforms on their ``in_keys`` (observation and next observation,
            action), as a transform on a replay buffer would.
        device: where the batch goes (defaults to where it is).
    """

    def __init__(
        self,
        replay_buffer,
        *,
        batch_size: int,
        horizon: int | None,
        normalizers: Mapping[str, Any] | None = None,
        device: torch.device | str | None = None,
    ):
        if batch_size < 1 or (horizon is not None and horizon < 1):
            raise ValueError(f"batch_size and horizon must be >= 1, got {batch_size}, {horizon}")
        self.replay_buffer = replay_buffer
        self.batch_size = batch_size
        self.horizon = horizon
        self.normalizers = dict(normalizers or {})
        self.device = device
        # applied as transforms on the sampled TensorDict (their own in_keys; an entry a batch
        # lacks, e.g. ("next", "observation") of a plain window, is skipped)
        keys = {"observation": ["observation", ("next", "observation")], "action": ["action"]}
        self._transforms = []
        for role, normalizer in self.normalizers.items():
            if role not in keys:
                raise ValueError(
                    f"normalizers: unknown entry {role!r}; expected 'observation', 'action'"
                )
            transform = normalizer.to_transform(in_keys=keys[role])
            transform.set_missing_tolerance(True)
            self._transforms.append(transform)

    def __call__(self, batch: TensorDictBase | None = None) -> TensorDictBase:
        if self.horizon is None:
            sample = self.replay_buffer.sample(self.batch_size)
        else:
            sample = self.replay_buffer.sample(self.batch_size * self.horizon)
            if sample.batch_size != torch.Size([self.batch_size, self.horizon]):
                sample = sample.reshape(self.batch_size, self.horizon)
        for transform in self._transforms:  # the normalizers are TorchRL transforms
            sample = transform(sample)
        return sample.to(self.device) if self.device is not None else sample

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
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
        return {"history": json.dumps(self.history)}  # a string: any checkpoint format keeps it

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        self.history = [(int(s), dict(v)) for s, v in json.loads(state_dict.get("history", "[]"))]

    def register(self, trainer: Trainer, name: str | None = None) -> None:
        self._trainer = trainer
        trainer.register_op("post_steps", self)
        trainer.register_module(name or f"planner_{self.name}".replace("/", "_"), self)


class BestValidationHook(TrainerHookBase):
    """``post_steps``: a held-out loss every ``interval`` rounds and at the last; keeps the best weights.

    Args:
        metric (callable): ``metric() -> dict`` of floats, computed on held-out data with the
            current weights; ``key`` names the entry to minimize.
        module (nn.Module): whose ``state_dict`` is kept at the best evaluation.
        interval (int): rounds between evaluations.
        key (str): the entry of ``metric()`` that ranks evaluations. Defaults to ``"mse_normalized"``.

    Every float of ``metric()`` is logged as ``validation/<name>``. :meth:`restore` loads the best
    weights into ``module`` (:attr:`best_step`, :attr:`best` say which); the best weights and the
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
        return {
            "history": json.dumps(self.history),
            "best": self.best,
            "best_step": self.best_step,
            "best_state": self.best_state or {},
        }

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        self.history = [(int(s), dict(v)) for s, v in json.loads(state_dict.get("history", "[]"))]
        self.best = float(state_dict.get("best", float("inf")))
        self.best_step = int(state_dict.get("best_step", -1))
        best_state = state_dict.get("best_state") or None
        self.best_state = None if best_state is None else dict(best_state)

    def register(self, trainer: Trainer, name: str = "validation") -> None:
        self._trainer = trainer
        trainer.register_op("post_steps", self)
        trainer.register_module(name, self)


@dataclass
class OptimizerGroup:
    """One network's optimizer in a :class:`PerNetworkStepper`.

    Args:
        name: the group's name (``"actor"``, ``"qvalue"``, ...), used in checkpoints.
        loss_keys: the loss entries that train it (e.g. ``("loss_actor",)``).
        optimizer: its optimizer (e.g. ``make_adam(loss.actor_network_params.values(True, True), 3e-4)``).
        every: it steps every ``every`` updates (TD3's delayed actor: 2), counted from update 0.
    """

    name: str
    loss_keys: Sequence[str]
    optimizer: torch.optim.Optimizer
    every: int = 1


class PerNetworkStepper(OptimizationStepper):
    """One optimizer per network, each on its own loss entries and schedule (TorchRL's sota scripts).

    TorchRL's IQL / CQL / TD3+BC sota-implementations keep an Adam per network (actor, critic,
    value) with its own learning rate, and TD3+BC updates the actor and the target networks only
    every ``policy_update_delay`` critic updates. Each update here backpropagates the sum of the
    due groups' loss entries (TorchRL's losses detach the other networks, so each entry reaches
    only its own network), steps those groups' optimizers, and steps ``target_updater`` when
    update ``k`` satisfies ``k % target_every == 0``. The optimizers' states and the update
    counter are checkpointed with the trainer.
    """

    def __init__(
        self,
        groups: Sequence[OptimizerGroup],
        *,
        target_updater=None,
        target_every: int = 1,
        clip_norm: float | None = None,
    ):
        names = [g.name for g in groups]
        if not groups or len(set(names)) != len(names):
            raise ValueError(f"expected optimizer groups with distinct names, got {names}")
        for g in groups:
            if not isinstance(g.every, int) or g.every < 1:
                raise ValueError(
                    f"optimizer group {g.name!r}: every must be an int >= 1, got {g.every!r}"
                )
        if not isinstance(target_every, int) or target_every < 1:
            raise ValueError(f"target_every must be an int >= 1, got {target_every!r}")
        self.groups = list(groups)
        self.target_updater = target_updater
        self.target_every = target_every
        self.clip_norm = clip_norm
        self.updates = 0

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        k, self.updates = self.updates, self.updates + 1
        losses = trainer.compute_loss(sub_batch)
        due = [g for g in self.groups if k % g.every == 0]
        missing = [key for g in due for key in g.loss_keys if key not in losses.keys()]
        if missing:
            raise KeyError(f"the loss returned no {missing} (it has {sorted(losses.keys())})")
        total = sum(losses.get(key) for g in due for key in g.loss_keys)
        total.backward()
        for g in due:
            if self.clip_norm is not None:
                params = [p for group in g.optimizer.param_groups for p in group["params"]]
                torch.nn.utils.clip_grad_norm_(params, self.clip_norm)
            g.optimizer.step()
        for g in self.groups:  # gradients of groups not due this update are dropped
            g.optimizer.zero_grad(set_to_none=True)
        if self.target_updater is not None and k % self.target_every == 0:
            self.target_updater.step()
        return losses.detach()

    def state_dict(self) -> dict[str, Any]:
        return {"updates": self.updates, **{g.name: g.optimizer.state_dict() for g in self.groups}}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        self.updates = int(state_dict.get("updates", 0))
        for g in self.groups:
            if g.name in state_dict:
                g.optimizer.load_state_dict(state_dict[g.name])


class _OfflineStepper(MixedPrecisionOptimizationStepper):
    """TorchRL's accumulating stepper, reporting the same metric keys at every micro-batch.

    The Trainer averages the metrics of the micro-batches of one update key by key; the
    parent reports ``grad_norm`` only at the micro-batch that steps Adam, so with
    accumulation it is left out (the Trainer would fail on the missing key)."""

    def step(self, trainer, sub_batch):
        metrics = super().step(trainer, sub_batch)
        if self.gradient_accumulation_steps > 1:
            metrics.pop("grad_norm", None)
        return metrics


class _OfflineTrainer(Trainer):
    """TorchRL's ``Trainer`` whose progress bar keeps a name (the stage) before its metrics."""

    progress_desc: str | None = None

    def _pbar_description(self) -> None:
        super()._pbar_description()
        if self.progress_bar and self.progress_desc:
            metrics = self._pbar.desc.rstrip(": ")
            self._pbar.set_description(
                self.progress_desc + (f" ({metrics})" if metrics else ""), refresh=False
            )


def make_offline_trainer(
    loss,
    replay_buffer,
    *,
    batch_size: int,
    horizon: int | None,
    steps: int,
    lr: float,
    normalizers: Mapping[str, Any] | None = None,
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
    ``world_size * batch_size``; only rank 0 logs. (No ``save_file`` with DDP yet.)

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
    from torchrl.checkpoint import Checkpoint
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
        if save_file is not None:
            raise ValueError("save_file (resumable checkpoints) is not supported with ddp=True yet")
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
        checkpoint=Checkpoint() if save_file is not None else None,
    )
    trainer.progress_desc = progress_desc
    if progress_desc and trainer.progress_bar:  # named from the first frame
        trainer.register_op("setup", lambda: trainer._pbar.set_description(progress_desc))
    WindowBatchHook(
        replay_buffer,
        batch_size=batch_size,
        horizon=horizon,
        normalizers=normalizers,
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
        RNGState().register(trainer)
        # a save killed mid-way leaves only its staging folder (the checkpoint itself is
        # published atomically): drop those, then resume from the last complete checkpoint
        for stale in save_file.parent.glob(f".{save_file.name}.stage-*"):
            shutil.rmtree(stale, ignore_errors=True)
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
        _write_record(save_file, record, shapes)
        if save_file.exists():
            try:
                trainer.load_from_file(save_file)
            except (RuntimeError, KeyError, ValueError) as err:
                from torchrl_dadp.checkpoints import CheckpointError

                raise CheckpointError(
                    f"{save_file.resolve()}: the trainer state there does not fit this trainer "
                    f"({type(err).__name__}: {str(err).splitlines()[0][:200]}); delete it to train "
                    "from the start, or use another run folder"
                ) from err
    return trainer
