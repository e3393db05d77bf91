"""Trained components end to end: data → diffusion + VAE + J → DADP planner in TorchRL rollouts."""

from __future__ import annotations

import pytest
import torch

from torchrl_dadp.data import GaussianNormalizer, LimitsNormalizer, load_offline_dataset
from torchrl_dadp.data.generation.locomotion import rollout_episodes
from torchrl_dadp.envs import MAZES, make_locomotion_env, make_maze2d_env, plan_inconsistency
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
)
from torchrl_dadp.normalization import Normalization
from torchrl_dadp.objectives import DiffusionLoss, DynamicsVAELoss, ReturnLoss


def _train(loss, sample, steps, keys, lr=1e-3):
    opt = torch.optim.Adam(loss.parameters(), lr=lr)
    for _ in range(steps):
        out = loss(sample())
        total = sum(out[k] for k in keys)
        opt.zero_grad()
        total.backward()
        opt.step()
    return float(total.detach())


def _normalized_windows(rb, obs_norm, act_norm):
    batch = rb.sample()
    batch["observation"] = obs_norm.normalize(batch["observation"])
    batch["next", "observation"] = obs_norm.normalize(batch["next", "observation"])
    batch["action"] = act_norm.normalize(batch["action"])
    return batch


@pytest.fixture(scope="module")
def maze_components(_umaze_20k_cache):
    torch.manual_seed(0)
    arrays, _ = _umaze_20k_cache  # the session's shared dataset (conftest), read only
    rb = load_offline_dataset(
        arrays, horizon=32, batch_size=32, maze2d_goal=MAZES["umaze"].eval_goal
    )
    data = rb.transitions
    obs_norm, act_norm = (
        LimitsNormalizer.fit(data["observation"]),
        LimitsNormalizer.fit(data["action"]),
    )
    layout = TransitionLayout(4, 2)
    model = TrajectoryDiffusion(
        TemporalUnet(6, dim=16, dim_mults=(1, 2, 4)),
        layout,
        num_steps=16,
        prediction_type="sample",
        clip_denoised=True,
    )
    _train(
        DiffusionLoss(model, action_weight=1.0, condition_on_goal=True),
        lambda: _normalized_windows(rb, obs_norm, act_norm),
        300,
        ["loss_diffusion"],
    )
    vae = ForwardDynamicsVAE(4, 2, hidden_dim=128)
    _train(
        DynamicsVAELoss(vae, kl_weight=0.1),
        lambda: _normalized_windows(rb, obs_norm, act_norm),
        600,
        ["loss_reconstruction", "loss_kl", "loss_mse"],
    )
    return model, vae, obs_norm, act_norm


def test_maze_alignment_lowers_energy_of_trained_plans(maze_components):
    model, vae, obs_norm, _ = maze_components
    energy = DynamicsEnergy(vae, model.layout)
    s0 = obs_norm.normalize(torch.tensor([[1.0, -1.0, 0.0, 0.0]])).repeat(32, 1)
    goal = obs_norm.normalize(
        torch.cat([torch.as_tensor(MAZES["umaze"].eval_goal, dtype=torch.float32), torch.zeros(2)])
    )
    goal = goal.expand(32, 4)
    plans = {}
    for beta in (0.0, 1.0):
        guide, _ = make_guide("dadp-f", forward_energy=energy, beta=beta) if beta else (None, None)
        plans[beta] = model.sample(
            horizon=32,
            observation=s0,
            goal=goal,
            guide=guide,
            generator=torch.Generator().manual_seed(0),
        ).trajectory
    with torch.no_grad():
        assert energy(plans[1.0]).mean() < energy(plans[0.0]).mean()


@pytest.mark.parametrize("replan_every", [None, 8, 1])
def test_maze_planner_open_and_closed_loop(maze_components, replan_every):
    model, vae, obs_norm, act_norm = maze_components
    guide, _ = make_guide("dadp-f", forward_energy=DynamicsEnergy(vae, model.layout), beta=0.1)
    planner = DADPPlanner(
        model,
        horizon=32,
        guide=guide,
        num_candidates=2,
        replan_every=replan_every,
        action_mode="track",
        normalization=Normalization(observation=obs_norm, action=act_norm),
        goal_key="desired_goal",
    )
    env = make_maze2d_env("umaze", seed=1)
    env.append_transform(planner.make_tensordict_primer())
    td = env.rollout(24 if replan_every != 1 else 6, policy=planner)
    env.close()
    assert torch.isfinite(td["action"]).all() and td["action"].abs().max() <= 1.0
    obs_plan, _ = model.layout.unpack(td["planner", "trajectory"])
    replanned = td["planner", "step"].squeeze(-1) == 0
    torch.testing.assert_close(
        obs_plan[replanned][:, 0], td["observation"][replanned], atol=1e-4, rtol=0
    )
    err = plan_inconsistency(td, model.layout)
    assert torch.isfinite(err).all()


def test_hopper_planner_with_trained_parts():
    torch.manual_seed(0)
    arrays = rollout_episodes("Hopper-v5", None, steps=4000, seed=0, num_envs=4, progress=False)
    rb = load_offline_dataset(arrays, horizon=8, batch_size=32, pad=True, discount=0.99)
    data = rb.transitions
    obs_norm, act_norm = (
        GaussianNormalizer.fit(data["observation"]),
        GaussianNormalizer.fit(data["action"]),
    )
    layout = TransitionLayout(11, 3)
    model = TrajectoryDiffusion(TemporalUnet(14, dim=16, dim_mults=(1, 2)), layout, num_steps=8)
    _train(
        DiffusionLoss(model),
        lambda: _normalized_windows(rb, obs_norm, act_norm),
        150,
        ["loss_diffusion"],
    )
    J = ReturnPredictor(14, 8, dim=16, dim_mults=(1, 2))
    loc, scale = ReturnLoss.fit_target(data["return_to_go"])
    _train(
        ReturnLoss(J, model.process, layout, target_loc=loc, target_scale=scale),
        lambda: _normalized_windows(rb, obs_norm, act_norm),
        150,
        ["loss_return"],
    )
    vae = ForwardDynamicsVAE(11, 3, hidden_dim=64)
    _train(
        DynamicsVAELoss(vae, kl_weight=0.1),
        lambda: _normalized_windows(rb, obs_norm, act_norm),
        150,
        ["loss_reconstruction", "loss_kl", "loss_mse"],
    )
    guide, _ = make_guide(
        "dadp-f", return_predictor=J, forward_energy=DynamicsEnergy(vae, layout), lam=0.9, beta=0.1
    )
    for replan_every in (1, 4):
        planner = DADPPlanner(
            model,
            horizon=8,
            guide=guide,
            return_predictor=J,
            num_candidates=8,
            replan_every=replan_every,
            normalization=Normalization(observation=obs_norm, action=act_norm),
        )
        env = make_locomotion_env("Hopper-v5", seed=0)
        env.append_transform(planner.make_tensordict_primer())
        td = env.rollout(12, policy=planner)
        env.close()
        assert torch.isfinite(td["action"]).all() and td["action"].abs().max() <= 1.0
        _, act_plan = layout.unpack(td["planner", "trajectory"])
        step = td["planner", "step"].squeeze(-1)
        torch.testing.assert_close(
            td["action"], act_plan[torch.arange(len(step)), step].clamp(-1, 1)
        )
