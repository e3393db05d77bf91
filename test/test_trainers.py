"""DADP losses inside TorchRL's Trainer: window hook, EMA hook, evaluation hook, checkpoint + resume."""

from __future__ import annotations

import pytest
import torch
from torchrl.objectives import SoftUpdate
from torchrl.record.loggers import CSVLogger

from torchrl_dadp.data import LimitsNormalizer, load_offline_dataset
from torchrl_dadp.data.generation.maze2d import generate_maze2d
from torchrl_dadp.envs import MAZES, make_maze2d_env
from torchrl_dadp.modules import (
    DADPPlanner,
    ForwardDynamicsVAE,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
)
from torchrl_dadp.normalization import Normalization
from torchrl_dadp.objectives import DiffuserEMA, DiffusionLoss, DynamicsVAELoss
from torchrl_dadp.trainers import (
    BestValidationHook,
    OfflineUpdates,
    PlannerEvaluationHook,
    ResumableStage,
    WindowBatchHook,
    make_adam,
    make_offline_trainer,
)


@pytest.fixture(scope="module")
def maze_buffer():
    arrays, _ = generate_maze2d("umaze", steps=5_000, seed=0, progress=False)
    rb = load_offline_dataset(arrays, horizon=8, maze2d_goal=MAZES["umaze"].eval_goal)
    data = rb.transitions
    normalizers = {
        "observation": LimitsNormalizer.fit(data["observation"]),
        "action": LimitsNormalizer.fit(data["action"]),
    }
    return rb, normalizers


def _diffusion_loss():
    torch.manual_seed(0)
    model = TrajectoryDiffusion(
        TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4
    )
    return DiffusionLoss(model)


def test_window_hook_returns_normalized_windows(maze_buffer):
    rb, normalizers = maze_buffer
    batch = WindowBatchHook(rb, batch_size=5, horizon=8, normalization=normalizers)()
    assert batch.batch_size == torch.Size([5, 8])
    # limits normalization maps the data into [-1, 1]; raw positions reach beyond it
    assert batch["observation"].abs().max() <= 1.0 + 1e-5
    assert batch["action"].abs().max() <= 1.0 + 1e-5
    raw = normalizers["observation"].denormalize(batch["observation"])
    # consecutive steps of a window are consecutive steps of the dataset
    assert torch.allclose(
        normalizers["observation"].denormalize(batch["next", "observation"][:, :-1]),
        raw[:, 1:],
        atol=1e-5,
    )
    with pytest.raises(ValueError, match="batch_size"):
        WindowBatchHook(rb, batch_size=0, horizon=8)


def test_offline_updates_counts_and_resumes():
    updates = OfflineUpdates(3)
    assert [b.batch_size for b in updates] == [torch.Size([1])] * 3
    resumed = OfflineUpdates(5)
    resumed.load_state_dict({"completed": 3})
    assert len(list(resumed)) == 2
    with pytest.raises(ValueError, match="total"):
        OfflineUpdates(-1)


def test_trainer_lowers_the_vae_loss(maze_buffer, tmp_path):
    rb, normalizers = maze_buffer
    torch.manual_seed(0)
    loss = DynamicsVAELoss(ForwardDynamicsVAE(4, 2, hidden_dim=64, latent_dim=8), kl_weight=0.1)
    hook = WindowBatchHook(rb, batch_size=16, horizon=8, normalization=normalizers)
    fixed = hook()
    before = float(loss(fixed)["loss_mse"].detach())
    logger = CSVLogger("vae", log_dir=str(tmp_path))
    trainer = make_offline_trainer(
        loss,
        rb,
        batch_size=16,
        horizon=8,
        steps=300,
        lr=1e-3,
        normalization=normalizers,
        logger=logger,
        log_interval=10,
        progress_bar=False,
    )
    trainer.train()
    assert trainer._optim_count == 300
    assert float(loss(fixed)["loss_mse"].detach()) < 0.2 * before
    logged = list((tmp_path / "vae" / "scalars").glob("loss_mse*"))
    assert logged and len(logged[0].read_text().splitlines()) > 5


def test_ema_hook_follows_soft_update_formula(maze_buffer):
    rb, normalizers = maze_buffer
    loss = _diffusion_loss()
    ema = SoftUpdate(loss, eps=0.9)
    target = next(iter(loss.target_diffusion_model_params.values(True, True))).clone()
    trainer = make_offline_trainer(
        loss,
        rb,
        batch_size=4,
        horizon=8,
        steps=1,
        lr=1e-2,
        normalization=normalizers,
        target_updater=ema,
        progress_bar=False,
    )
    trainer.train()
    online = next(iter(loss.diffusion_model_params.values(True, True)))
    updated = next(iter(loss.target_diffusion_model_params.values(True, True)))
    assert torch.allclose(updated, 0.9 * target + 0.1 * online.detach(), atol=1e-6)


def test_trainer_checkpoint_resumes_remaining_updates(maze_buffer, tmp_path):
    rb, normalizers = maze_buffer
    file = tmp_path / "trainer"
    kwargs = dict(batch_size=4, horizon=8, lr=1e-3, normalization=normalizers, progress_bar=False)
    loss = _diffusion_loss()
    trainer = make_offline_trainer(loss, rb, steps=4, save_file=file, save_interval=2, **kwargs)
    trainer.train()
    saved = {k: v.clone() for k, v in loss.state_dict().items()}
    assert file.exists()

    # a new process: fresh weights, same file -> the saved weights and the round counter come back
    resumed_loss = _diffusion_loss()
    torch.nn.init.zeros_(next(resumed_loss.parameters()))
    resumed = make_offline_trainer(resumed_loss, rb, steps=6, save_file=file, **kwargs)
    for k, v in resumed_loss.state_dict().items():
        assert torch.equal(v, saved[k]), k
    assert resumed.collected_frames == 4
    resumed.train()
    assert resumed._optim_count == 6  # only the two remaining updates ran


def test_resumable_stage_lifecycle(maze_buffer, tmp_path, caplog):
    """new -> interrupted (trainer state, resumed where it stopped) -> finished; a state saved
    with other settings is refused by check() before anything trains."""
    import logging

    from torchrl_dadp.checkpoints import CheckpointError

    rb, normalizers = maze_buffer
    kwargs = dict(batch_size=4, horizon=8, lr=1e-3, normalization=normalizers, progress_bar=False)
    log = logging.getLogger("stage-test")
    stage = ResumableStage(tmp_path, "diffusion", settings={"lr": 1e-3}, title="model", log=log)
    with caplog.at_level(logging.INFO, logger="stage-test"):
        assert stage.announce() == "new"
        stage.train(_diffusion_loss(), rb, steps=2, save_interval=1, **kwargs)
        assert stage.status == "interrupted"  # trainer state, no component checkpoint yet
        assert stage.announce() == "interrupted"
        resumed = stage.train(_diffusion_loss(), rb, steps=3, **kwargs)
    assert resumed._optim_count == 3 and resumed.collected_frames == 3
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "model: training"
    assert lines[1] == f"model: resuming from the trainer state in {tmp_path / 'diffusion_trainer'}"
    assert lines[2] == "model: resumed at update 2 of 3"

    other = ResumableStage(tmp_path, "diffusion", settings={"lr": 2e-3})
    with pytest.raises(CheckpointError, match=r"config\.lr"):
        other.check()
    stage.check()  # its own settings: nothing to refuse

    stage.checkpoint.write_bytes(b"")  # the app writes the component, then finishes the stage
    stage.finish()
    assert stage.status == "finished"
    assert not stage.trainer_state.exists()
    assert not (tmp_path / "diffusion_trainer.settings.json").exists()


def test_resuming_with_other_settings_names_each_difference(maze_buffer, tmp_path):
    from torchrl_dadp.checkpoints import CheckpointError

    rb, normalizers = maze_buffer
    file = tmp_path / "trainer"
    kwargs = dict(horizon=8, lr=1e-3, normalization=normalizers, progress_bar=False)
    make_offline_trainer(
        _diffusion_loss(), rb, batch_size=4, steps=2, save_file=file, settings={"dim": 8}, **kwargs
    ).train()
    with pytest.raises(CheckpointError) as err:
        make_offline_trainer(
            _diffusion_loss(),
            rb,
            batch_size=8,
            steps=2,
            save_file=file,
            settings={"dim": 16},
            **kwargs,
        )
    message = str(err.value)
    assert str(file.resolve()) in message and "batch_size=4 there, 8 now" in message
    assert "config.dim=8 there, 16 now" in message and "delete it" in message
    # another architecture: the loss's entries are named with both shapes, not a load traceback
    wider = DiffusionLoss(
        TrajectoryDiffusion(
            TemporalUnet(6, dim=16, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4
        )
    )
    with pytest.raises(CheckpointError, match=r"of shape \[\d+(, \d+)*\] there, \[\d+"):
        make_offline_trainer(
            wider, rb, batch_size=4, steps=2, save_file=file, settings={"dim": 8}, **kwargs
        )
    # more steps of the same settings: resumed
    resumed = make_offline_trainer(
        _diffusion_loss(), rb, batch_size=4, steps=3, save_file=file, settings={"dim": 8}, **kwargs
    )
    assert resumed.collected_frames == 2


def _maze_planner(trainer, normalizers, action_mode):
    """A one-plan U-Maze planner around the trainer's diffusion model (the hooks' ``make_policy``)."""
    return DADPPlanner(
        trainer.loss_module.diffusion_model,
        horizon=8,
        num_candidates=1,
        replan_every=None,
        action_mode=action_mode,
        normalization=Normalization(
            observation=normalizers["observation"], action=normalizers["action"]
        ),
        goal_key="desired_goal",
    )


def test_planner_evaluation_hook_logs_scores(maze_buffer):
    rb, normalizers = maze_buffer
    loss = _diffusion_loss()
    env = make_maze2d_env("umaze", max_episode_steps=5, seed=0)

    def make_policy(trainer):
        return _maze_planner(trainer, normalizers, "follow")

    hook = PlannerEvaluationHook(
        make_policy,
        env,
        interval=2,
        num_episodes=2,
        max_steps=5,
        score_name="maze2d-umaze-pointmaze",
    )
    trainer = make_offline_trainer(
        loss,
        rb,
        batch_size=4,
        horizon=8,
        steps=4,
        lr=1e-3,
        normalization=normalizers,
        evaluation=hook,
        progress_bar=False,
    )
    trainer.train()
    env.close()
    assert [step for step, _ in hook.history] == [2, 4]
    assert all(s["episodes"] == 2 for _, s in hook.history)
    with pytest.raises(ValueError, match="interval"):
        PlannerEvaluationHook(
            make_policy, env, interval=0, num_episodes=1, max_steps=1, score_name="x"
        )


def test_planner_evaluation_hook_leaves_training_unchanged(maze_buffer):
    """An evaluation along training runs on its own seeded stream: the trained weights are bitwise
    those of a run without it, and two evaluations of one model draw the same noise."""
    rb, normalizers = maze_buffer
    env = make_maze2d_env("umaze", max_episode_steps=4, seed=0)
    draws = []

    def make_policy(trainer):
        draws.append(torch.rand(()).item())  # the evaluation's stream, drawn where it starts
        return _maze_planner(trainer, normalizers, "plan")

    def train(with_hook):
        torch.manual_seed(0)
        loss = _diffusion_loss()
        hooks = [
            PlannerEvaluationHook(
                make_policy,
                env,
                interval=2,
                num_episodes=1,
                max_steps=4,
                score_name="maze2d-umaze-pointmaze",
                name=n,
            )
            for n in ("a", "b")
        ]
        trainer = make_offline_trainer(
            loss,
            rb,
            batch_size=4,
            horizon=8,
            steps=4,
            lr=1e-3,
            normalization=normalizers,
            evaluation=hooks if with_hook else None,
            progress_bar=False,
        )
        trainer.train()
        return loss, hooks

    plain, _ = train(False)
    evaluated, (a, b) = train(True)
    for k, v in plain.state_dict().items():
        torch.testing.assert_close(evaluated.state_dict()[k], v, rtol=0, atol=0, msg=k)
    assert [s for s, _ in a.history] == [2, 4]
    # every evaluation (two planners, two rounds) starts from the same seeded stream
    assert len(draws) == 4 and len(set(draws)) == 1
    env.close()


def _train_diffusion(rb, normalizers, steps, save_file=None):
    torch.manual_seed(0)
    loss = _diffusion_loss()
    ema = SoftUpdate(loss, eps=0.9)
    trainer = make_offline_trainer(
        loss,
        rb,
        batch_size=4,
        horizon=8,
        steps=steps,
        lr=1e-2,
        normalization=normalizers,
        target_updater=ema,
        save_file=save_file,
        save_interval=100,
        progress_bar=False,
    )
    trainer.train()
    return loss


def test_resumed_training_equals_uninterrupted_training(maze_buffer, tmp_path):
    """Weights, Adam moments, EMA, round counter and RNG state all come back: bitwise equal."""
    rb, normalizers = maze_buffer
    straight = _train_diffusion(rb, normalizers, 6)
    again = _train_diffusion(rb, normalizers, 6)
    for k, v in straight.state_dict().items():  # determinism: same seed, same weights
        assert torch.equal(v, again.state_dict()[k]), k
    file = tmp_path / "trainer"
    _train_diffusion(rb, normalizers, 4, save_file=file)  # "killed" after 4 rounds
    torch.manual_seed(123)  # the new process's RNG is elsewhere
    (tmp_path / ".trainer.stage-deadbeef").mkdir()  # a save killed half-way
    resumed = _train_diffusion(rb, normalizers, 6, save_file=file)
    assert not list(tmp_path.glob(".trainer.stage-*"))
    for k, v in straight.state_dict().items():
        assert torch.equal(v, resumed.state_dict()[k]), k


def test_make_adam_is_fused_and_follows_the_adam_rule():
    torch.manual_seed(0)
    a, b = torch.nn.Linear(6, 4), torch.nn.Linear(6, 4)
    b.load_state_dict(a.state_dict())
    fused, plain = make_adam(a.parameters(), lr=1e-2), torch.optim.Adam(b.parameters(), lr=1e-2)
    assert fused.defaults["fused"] is True and not plain.defaults["fused"]
    x = torch.randn(16, 6)
    for _ in range(5):
        for net, opt in ((a, fused), (b, plain)):
            opt.zero_grad()
            net(x).square().sum().backward()
            opt.step()
    for p, q in zip(a.parameters(), b.parameters()):
        assert torch.allclose(p, q, atol=1e-6)
    assert not torch.allclose(a.weight, torch.nn.Linear(6, 4).weight)
    # parameters the fused kernel cannot take fall back to the default implementation
    meta = torch.nn.Parameter(torch.zeros(3, device="meta"))
    assert make_adam([meta], lr=1e-3).defaults["fused"] is None


def _first(params):
    """The first trainable entry of a TensorDictParams (buffers are not averaged)."""
    return next(v for v in params.values(True, True) if v.requires_grad)


def test_diffuser_ema_schedule():
    """Diffuser's trainer: update k acts when k % 10 == 0, copying the model before step_start_ema and
    blending with decay 0.995 from then on; nothing happens between."""
    loss = _diffusion_loss()
    ema = DiffuserEMA(loss, eps=0.995, update_every=10, start_step=20)
    online = _first(loss.diffusion_model_params)
    key = next(k for k, v in loss.diffusion_model_params.items(True, True) if v is online)
    target = loss.target_diffusion_model_params.get(key)
    for k in range(41):
        before = target.clone()
        online.data.add_(0.01 * (k + 1))  # an "optimizer update"
        ema.step()
        if k % 10:
            assert torch.equal(target, before), k
        elif k < 20:
            assert torch.equal(target, online.detach()), k
        else:
            torch.testing.assert_close(target, 0.995 * before + 0.005 * online.detach())
            assert not torch.equal(target, online.detach())
    assert ema.counter == 41
    with pytest.raises(ValueError, match="update_every"):
        DiffuserEMA(loss, update_every=0)
    with pytest.raises(ValueError, match="start_step"):
        DiffuserEMA(loss, start_step=-1)


def test_gradient_accumulation_and_ema_counter_resume(maze_buffer, tmp_path):
    """gradient_accumulate_every=2: two batches per Adam update; `steps` counts updates, the EMA
    schedule steps once per update and its counter comes back with the trainer state."""
    rb, normalizers = maze_buffer
    drawn = []
    sample = rb.sample

    class Counting:
        horizon = rb.horizon  # a window buffer: sample(n) draws n windows

        def sample(self, n):
            drawn.append(n)
            return sample(n)

    loss = _diffusion_loss()
    ema = DiffuserEMA(loss, update_every=2, start_step=2)
    file = tmp_path / "trainer"
    kwargs = dict(
        batch_size=4,
        horizon=8,
        lr=1e-3,
        normalization=normalizers,
        progress_bar=False,
        gradient_accumulate_every=2,
        save_file=file,
        save_interval=3,
    )
    trainer = make_offline_trainer(loss, Counting(), steps=3, target_updater=ema, **kwargs)
    trainer.train()
    assert drawn == [4] * 6  # 3 updates x 2 batches of 4 windows
    adam_steps = {int(s["step"]) for s in trainer.optimizer.state.values()}
    assert adam_steps == {3}
    assert ema.counter == 3

    resumed_loss = _diffusion_loss()
    resumed_ema = DiffuserEMA(resumed_loss, update_every=2, start_step=2)
    resumed = make_offline_trainer(resumed_loss, rb, steps=5, target_updater=resumed_ema, **kwargs)
    assert resumed_ema.counter == 3
    resumed.train()
    assert resumed_ema.counter == 5
    assert {int(s["step"]) for s in resumed.optimizer.state.values()} == {5}
    with pytest.raises(ValueError, match="gradient_accumulate_every"):
        make_offline_trainer(loss, rb, steps=1, **{**kwargs, "gradient_accumulate_every": 0})


def test_accumulated_gradient_is_the_mean_of_the_batches(maze_buffer):
    """Accumulating two batches gives the gradient of their mean loss (Diffuser: loss / 2 per batch)."""
    rb, normalizers = maze_buffer
    hook = WindowBatchHook(rb, batch_size=4, horizon=8, normalization=normalizers)
    torch.manual_seed(5)
    batches = [hook(), hook()]
    loss = _diffusion_loss()
    grads = []
    for b in batches:
        torch.manual_seed(7)
        loss.zero_grad()
        loss(b)["loss_diffusion"].backward()
        grads.append(_first(loss.diffusion_model_params).grad.clone())
    it = iter(batches)
    trainer = make_offline_trainer(
        loss,
        rb,
        batch_size=4,
        horizon=8,
        steps=1,
        lr=1e-3,
        progress_bar=False,
        gradient_accumulate_every=2,
    )
    trainer._process_optim_batch_ops.clear()
    trainer.register_op("process_optim_batch", lambda _: next(it))
    seen = []
    param = _first(loss.diffusion_model_params)
    param.register_post_accumulate_grad_hook(lambda p: seen.append(p.grad.clone()))
    loss.zero_grad()
    torch.manual_seed(7)
    trainer.train()
    assert len(seen) == 2
    # after the second micro-batch the accumulated gradient is the mean of the two
    # (the second batch's noise draw differs from the solo run, so compare the first half only)
    torch.testing.assert_close(seen[0], grads[0] / 2)


def test_best_validation_hook_restores_the_best_weights(maze_buffer, tmp_path):
    """Evaluated every 2 updates and at the last; the weights of the lowest held-out loss come back,
    also through a trainer checkpoint."""
    rb, normalizers = maze_buffer
    loss = DynamicsVAELoss(ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4))
    vae = loss.vae
    scripted, snapshots = iter([3.0, 1.0, 2.0, 5.0]), {}

    def metric():
        snapshots[len(snapshots)] = {k: v.clone() for k, v in vae.state_dict().items()}
        return {"mse_normalized": next(scripted), "note": "x"}

    hook = BestValidationHook(metric, vae, interval=2)
    kwargs = dict(
        batch_size=8, horizon=None, lr=1e-2, normalization=normalizers, progress_bar=False
    )
    flat = load_offline_dataset(rb.transitions, horizon=None)
    trainer = make_offline_trainer(
        loss, flat, steps=5, validation=hook, save_file=tmp_path / "t", save_interval=100, **kwargs
    )
    trainer.train()
    assert [s for s, _ in hook.history] == [2, 4, 5]  # every 2 updates, and the last
    assert (hook.best, hook.best_step) == (1.0, 4)
    hook.restore()
    for k, v in vae.state_dict().items():
        assert torch.equal(v, snapshots[1][k]), k
    # a resumed trainer keeps the best weights and the history
    fresh = DynamicsVAELoss(ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4))
    again = BestValidationHook(metric, fresh.vae, interval=2)
    make_offline_trainer(fresh, flat, steps=5, validation=again, save_file=tmp_path / "t", **kwargs)
    assert (again.best, again.best_step, len(again.history)) == (1.0, 4, 3)
    again.restore()
    for k, v in fresh.vae.state_dict().items():
        assert torch.equal(v, snapshots[1][k]), k
    with pytest.raises(ValueError, match="interval"):
        BestValidationHook(metric, vae, interval=0)
