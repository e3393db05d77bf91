"""A researcher's first hour: wrong usages give one error that says what is wrong and what to do."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_dadp.envs import make_locomotion_env, make_maze2d_env
from torchrl_dadp.modules import DADPPlanner, TemporalUnet, TrajectoryDiffusion, TransitionLayout


def _planner(obs_dim=4, act_dim=2, **kwargs):
    torch.manual_seed(0)
    layout = TransitionLayout(obs_dim, act_dim)
    model = TrajectoryDiffusion(
        TemporalUnet(layout.transition_dim, dim=8, dim_mults=(1, 2)), layout, num_steps=3
    )
    return DADPPlanner(model, horizon=8, **kwargs)


def test_a_missing_key_is_a_key_error_naming_it_and_the_keys_present():
    planner = _planner(goal_key="goal")
    td = TensorDict({"obs": torch.zeros(2, 4), "is_init": torch.ones(2, 1, dtype=torch.bool)}, [2])
    with pytest.raises(KeyError, match=r"no 'observation' entry \(it has \['is_init', 'obs'\]\)"):
        planner(td)
    td["observation"] = torch.zeros(2, 4)
    with pytest.raises(KeyError, match=r"no 'goal' entry"):
        planner(td)
    # printed as written: nested keys dotted, no escaped quotes, the planner's own state left out
    td = TensorDict({"obs": torch.zeros(2, 4), "next": {"obs": torch.zeros(2, 4)}}, [2])
    td["planner", "_plan"] = torch.zeros(2, 8, 6)
    with pytest.raises(KeyError) as error:
        planner(td)
    assert str(error.value) == (
        "DADPPlanner: the input has no 'observation' entry (it has ['next.obs', 'obs']); name "
        "the entries with observation_key= / goal_key= / action_key="
    )


def test_a_planner_of_another_task_is_refused_with_both_sizes():
    hopper = _planner(11, 3)
    hopper.task = "hopper-medium"
    env = make_maze2d_env("umaze", seed=0)
    try:
        with pytest.raises(
            ValueError,
            match=r"the planner of 'hopper-medium' \(observation size 11, action size 3\) does not "
            r"fit the env .*\(observation size 4, action size 2\)",
        ):
            hopper.check_env(env)
        with pytest.raises(ValueError, match=r"got an observation of size 4; expected 11"):
            hopper(env.reset())
        maze = _planner(4, 2, goal_key="desired_goal")
        assert maze.check_env(env) is maze  # fits: returned, to chain
    finally:
        env.close()


def test_executing_plans_over_steps_without_the_primer_is_an_error_that_says_how():
    from torchrl.collectors import Collector

    planner = _planner(11, 3, replan_every=4)
    collector = Collector(
        lambda: make_locomotion_env("Hopper-v5"), planner, frames_per_batch=4, total_frames=4
    )
    try:
        with pytest.raises(
            RuntimeError,
            match=r"make_tensordict_primer\(\)\), or pass auto_register_policy_transforms=True",
        ):
            next(iter(collector))
    finally:
        collector.shutdown()
    # with the primer registered by the collector, the plans run over 4 steps
    collector = Collector(
        lambda: make_locomotion_env("Hopper-v5"),
        planner,
        frames_per_batch=4,
        total_frames=4,
        auto_register_policy_transforms=True,
    )
    batch = next(iter(collector))
    collector.shutdown()
    assert batch["planner", "step"].reshape(-1).tolist()[:2] == [0, 1]


def test_load_planner_paths_devices_keys_and_env(tmp_path):
    from torchrl_dadp import load_planner

    with pytest.raises(FileNotFoundError, match=r"missing\.pt: file not found"):
        load_planner(tmp_path / "missing.pt")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"device='cuda:0': CUDA is not available"):
            load_planner("pretrained:maze2d-umaze", device="cuda:0")
    if not torch.backends.mps.is_available():
        with pytest.raises(ValueError, match=r"device='mps': Apple's MPS is not available"):
            load_planner("pretrained:maze2d-umaze", device="mps")
    auto = load_planner("pretrained:maze2d-umaze", "diffuser", device="auto")
    assert auto.action_low.device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    # the entries it reads and writes can be renamed, as DADPPlanner's own keywords
    renamed = load_planner(
        "pretrained:maze2d-umaze", "diffuser", observation_key="obs", action_key="act", goal_key="g"
    )
    td = TensorDict(
        {
            "obs": torch.zeros(1, 4),
            "g": torch.ones(1, 2),
            "is_init": torch.ones(1, 1, dtype=torch.bool),
        },
        [1],
    )
    out = renamed(td)
    assert out["act"].shape == (1, 2) and "action" not in out.keys()
    # a planner of another task, given the env: one error with the task and both sizes
    env = make_maze2d_env("umaze", seed=0)
    try:
        with pytest.raises(
            ValueError,
            match=r"planner of 'hopper-medium' \(observation size 11, action size 3\) does not fit",
        ):
            load_planner("pretrained:hopper-medium", env=env)
        fits = load_planner("pretrained:maze2d-umaze", env=env)
        assert fits.task == "maze2d-umaze"
    finally:
        env.close()


def test_a_window_buffer_counts_windows_in_sample_as_in_its_constructor():
    import warnings

    from torchrl_dadp.data import load_offline_dataset
    from torchrl_dadp.data.generation.maze2d import generate_maze2d

    arrays, _ = generate_maze2d("umaze", steps=3000, seed=0, progress=False)
    rb = load_offline_dataset(arrays, horizon=16, batch_size=8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "conflicting batch sizes" warning
        assert rb.sample().shape == (8, 16)
        assert rb.sample(8).shape == (8, 16)
        assert rb.sample(3).shape == (3, 16)
    flat = load_offline_dataset(arrays, batch_size=8)  # single transitions: the same count
    assert flat.sample(5).shape == (5,)
    with pytest.raises(ValueError, match="batch_size must be a positive int"):
        rb.sample(0)


def test_one_named_progress_bar_per_stage(capsys):
    """Every frame of a stage's bar after its creation carries the stage's name (TorchRL's own
    description update drew an unnamed twin at each update)."""
    from torchrl_dadp.data import load_offline_dataset
    from torchrl_dadp.modules import ForwardDynamicsVAE
    from torchrl_dadp.objectives import DynamicsVAELoss
    from torchrl_dadp.trainers import make_offline_trainer

    g = torch.Generator().manual_seed(0)
    arrays = {
        "observations": torch.randn(200, 4, generator=g).numpy(),
        "actions": torch.rand(200, 2, generator=g).numpy(),
        "rewards": torch.zeros(200).numpy(),
        "terminals": torch.zeros(200).numpy(),
        "timeouts": (torch.arange(200) % 50 == 49).numpy(),
    }
    rb = load_offline_dataset(arrays)
    loss = DynamicsVAELoss(ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4))
    trainer = make_offline_trainer(
        loss,
        rb,
        batch_size=8,
        horizon=None,
        steps=5,
        lr=1e-3,
        progress_desc="forward VAE",
        log_interval=1,
    )
    trainer.train()
    frames = [f for f in capsys.readouterr().err.replace("\r", "\n").splitlines() if "%|" in f]
    assert len(frames) >= 5
    assert all(f.startswith("forward VAE") for f in frames[1:]), frames


def test_every_loss_names_a_missing_key_and_lists_the_mask_it_reads():
    from tensordict import TensorDict

    from torchrl_dadp.modules import (
        DADPGuide,
        DiffusionProcess,
        DynamicsEnergy,
        ForwardDynamicsVAE,
        ReturnPredictor,
    )
    from torchrl_dadp.objectives import DADPGuidanceLoss, DiffusionLoss, DynamicsVAELoss, ReturnLoss

    layout = TransitionLayout(4, 2)
    model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), layout, num_steps=3)
    energy = DynamicsEnergy(ForwardDynamicsVAE(4, 2, hidden_dim=8, latent_dim=2), layout)
    losses = {
        "DiffusionLoss": DiffusionLoss(model),
        "ReturnLoss": ReturnLoss(
            ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4)), DiffusionProcess(num_steps=3), layout
        ),
        "DynamicsVAELoss": DynamicsVAELoss(ForwardDynamicsVAE(4, 2, hidden_dim=8, latent_dim=2)),
        "DADPGuidanceLoss": DADPGuidanceLoss(
            DADPGuide(forward_energy=energy, beta_forward=0.1), layout
        ),
    }
    batch = TensorDict({"obs": torch.zeros(2, 8, 4)}, [2, 8])
    for name, loss in losses.items():
        assert ("collector", "mask") in loss.in_keys, name  # the step mask it honours
        with pytest.raises(
            KeyError, match=rf"{name}: the input has no 'observation' entry .*\['obs'\]"
        ):
            loss(batch)
        loss.set_keys(observation="obs")
        assert "obs" in loss.in_keys and "observation" not in loss.in_keys
        with pytest.raises(KeyError, match=rf"{name}: the input has no 'action' entry"):
            loss(batch)
