"""The compute curve's parts and the options beside the paper's planner it measures: snapshots
along training, goal-aware replanning (the goal placed by its distance, or held near it), the
first/last-transition loss weights and plans parameterized relative to s_0."""

from __future__ import annotations

import pytest
import torch
from conftest import planner_spec_of
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from torchrl_dadp.checkpoints import (
    load_diffusion_checkpoint,
    save_diffusion_checkpoint,
    snapshot_path,
    snapshots_of,
)
from torchrl_dadp.data import load_offline_dataset
from torchrl_dadp.modules import (
    ForwardDynamicsVAE,
    PlannerSpec,
    PlanProposal,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_planner,
)
from torchrl_dadp.objectives import DiffusionLoss, DynamicsVAELoss
from torchrl_dadp.trainers import SnapshotHook, make_offline_trainer


def _model(obs_dim=4, act_dim=2, num_steps=4, **kwargs):
    torch.manual_seed(0)
    layout = TransitionLayout(obs_dim, act_dim)
    net = TemporalUnet(layout.transition_dim, dim=8, dim_mults=(1, 2))
    return TrajectoryDiffusion(net, layout, num_steps=num_steps, **kwargs)


def _buffer(n=200, horizon=None):
    g = torch.Generator().manual_seed(0)
    arrays = {
        "observations": torch.randn(n, 4, generator=g).numpy(),
        "actions": torch.rand(n, 2, generator=g).numpy(),
        "rewards": torch.zeros(n).numpy(),
        "terminals": torch.zeros(n).numpy(),
        "timeouts": (torch.arange(n) % 50 == 49).numpy(),
    }
    return load_offline_dataset(arrays, horizon=horizon)


# ---------------------------------------------------------------------------
# snapshots


def _train_vae(steps, hook_updates=None):
    torch.manual_seed(0)
    vae = ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4)
    trainer = make_offline_trainer(
        DynamicsVAELoss(vae),
        _buffer(),
        batch_size=8,
        horizon=None,
        steps=steps,
        lr=1e-3,
        progress_bar=False,
    )
    saved = {}
    if hook_updates is not None:
        hook = SnapshotHook(
            lambda u: saved.setdefault(u, {k: v.clone() for k, v in vae.state_dict().items()}),
            hook_updates,
        )
        hook.register(trainer)
    trainer.train()
    return vae, saved, trainer


def test_snapshots_are_the_weights_at_their_update_and_leave_training_unchanged():
    plain, _, _ = _train_vae(6)
    hooked, saved, trainer = _train_vae(6, [6, 2, 4])
    assert sorted(saved) == [2, 4, 6]
    for k, v in plain.state_dict().items():  # the hook reads the weights only
        assert torch.equal(v, hooked.state_dict()[k])
        assert torch.equal(v, saved[6][k])  # the last snapshot is the finished model
    short, _, _ = _train_vae(2)  # a run stopped at update 2 has snapshot 2's weights
    assert all(torch.equal(v, saved[2][k]) for k, v in short.state_dict().items())
    assert not all(torch.equal(v, saved[4][k]) for k, v in short.state_dict().items())
    hook = trainer._modules["snapshots"]  # checkpointed with the trainer: what was saved
    again = SnapshotHook(print, [2, 4, 6])
    again.load_state_dict(hook.state_dict())
    assert again.saved == [2, 4, 6]


@pytest.mark.parametrize("updates", [[0, 4], [2, 2], [-1]])
def test_snapshot_counts_are_checked(updates):
    with pytest.raises(ValueError, match="snapshot updates must be distinct counts >= 1"):
        SnapshotHook(print, updates)


def test_snapshot_files_are_listed_by_update(tmp_path):
    model = _model()
    for u in (16000, 2000, 4000):
        path = snapshot_path(tmp_path / "checkpoints", u)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_diffusion_checkpoint(path, model, extra={"update": u})
    assert snapshot_path(tmp_path, 2000).name == "diffusion_00002000.pt"
    assert snapshots_of(tmp_path) == [2000, 4000, 16000]  # the run folder
    assert snapshots_of(tmp_path / "checkpoints") == [2000, 4000, 16000]  # or its checkpoints/
    _, _, ckpt = load_diffusion_checkpoint(snapshot_path(tmp_path / "checkpoints", 4000))
    assert ckpt["extra"]["update"] == 4000


# ---------------------------------------------------------------------------
# goal-aware replanning


def test_inpainting_holds_the_goal_from_its_index_on():
    layout = TransitionLayout(4, 2)
    obs, goal = torch.zeros(2, 4), torch.tensor([[1.0, 2.0, 0.0, 0.0], [3.0, 4.0, 0.0, 0.0]])
    c = layout.inpainting(6, observation=obs, goal=goal, goal_index=torch.tensor([2, 5]))
    x = c.apply(torch.full((2, 6, 6), 9.0))
    states = layout.unpack(x)[0]
    assert torch.equal(states[0, 0], obs[0]) and torch.equal(states[1, 0], obs[1])
    assert torch.equal(states[0, 2:], goal[0].expand(4, 4))  # reached at 2, held to the end
    assert torch.equal(states[0, 1], torch.full((4,), 9.0))  # free before it
    assert torch.equal(states[1, 5], goal[1]) and torch.equal(
        states[1, 1:5], torch.full((4, 4), 9.0)
    )
    assert torch.equal(layout.unpack(x)[1], torch.full((2, 6, 2), 9.0))  # actions never fixed
    # without goal_index: the paper's s_{H-1}, as before
    paper = layout.inpainting(6, observation=obs, goal=goal)
    last = layout.inpainting(6, observation=obs, goal=goal, goal_index=torch.tensor([5, 5]))
    x0 = torch.randn(2, 6, 6)
    assert torch.equal(paper.apply(x0), last.apply(x0))
    with pytest.raises(ValueError, match=r"goal_index must be in \[1, horizon - 1 = 5\]"):
        layout.inpainting(6, observation=obs, goal=goal, goal_index=torch.tensor([0, 5]))
    with pytest.raises(ValueError, match="goal_index of shape"):
        layout.inpainting(6, observation=obs, goal=goal, goal_index=torch.tensor([2]))
    with pytest.raises(ValueError, match="goal_index needs a goal"):
        layout.inpainting(6, observation=obs, goal_index=torch.tensor([2, 2]))


def test_goal_index_from_distance_and_hold():
    model = _model()
    p = PlanProposal(model, horizon=16, goal_speed=0.05, goal_hold=0.2)
    obs = torch.tensor([[1.0, 1.0, 0.3, 0.0]] * 4)
    goal = torch.tensor([[1.1, 1.0], [1.3, 1.4], [5.0, 1.0], [1.0, 1.25]])
    # distances 0.1 (held), 0.5 -> 10 steps, 4.0 -> past the horizon (15), 0.25 -> 5
    assert p.goal_index(obs, goal).tolist() == [1, 10, 15, 5]
    assert PlanProposal(model, horizon=16).goal_index(obs, goal) is None  # the paper's
    assert PlanProposal(model, horizon=16, goal_hold=0.2).goal_index(obs, goal).tolist() == [
        1,
        15,
        15,
        15,
    ]
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="goal_speed must be a positive distance"):
            PlanProposal(model, horizon=16, goal_speed=bad)
    with pytest.raises(ValueError, match="goal_hold must be a positive distance"):
        PlanProposal(model, horizon=16, goal_hold=0.0)


def test_goal_index_from_the_previous_plans_arrival():
    model = _model()
    p = PlanProposal(model, horizon=8, goal_arrival=0.1, warm_start=1)
    goal = torch.tensor([[1.0, 0.0]]).expand(5, 2)
    obs = torch.zeros(5, 4)
    obs[3, 0], obs[4, 0] = 0.6, 0.3  # agents part of the way along their previous plan
    # raw previous plans [n, H, 6] (Diffuser's (a, s) rows; s = (x, y, vx, vy)): x along the path
    previous, x = torch.zeros(5, 8, 6), p.layout.observation_slice.start
    path = torch.tensor([0.0, 0.3, 0.6, 0.95, 1.0, 1.0, 1.0, 1.0])  # arrives at index 3
    previous[[0, 3, 4], :, x] = path
    previous[1, :, x] = torch.linspace(0.0, 0.5, 8)  # never within 0.1: s_{H-1}
    previous[2, :, x] = 1.0  # arrived at 0: index 1, never 0 (s_0 is the agent's)
    # the arrival less the agent's place on the plan: 3 - 0, 7, 1, 3 - 2, 3 - 1
    assert p.goal_index(obs, goal, previous).tolist() == [3, 7, 1, 1, 2]
    assert p.goal_index(obs, goal).tolist() == [7] * 5  # no previous plan: s_{H-1}
    # without an arrival, goal_speed's straight line (distance / 0.25)
    both = PlanProposal(model, horizon=8, goal_arrival=0.1, goal_speed=0.25, warm_start=1)
    assert both.goal_index(obs, goal, previous).tolist() == [3, 4, 1, 1, 2]
    with pytest.raises(ValueError, match="goal_arrival must be a positive distance"):
        PlanProposal(model, horizon=8, goal_arrival=-0.5, warm_start=1)
    with pytest.raises(ValueError, match="goal_arrival reads the previous plan.*set warm_start"):
        PlanProposal(model, horizon=8, goal_arrival=0.5)


def test_a_warm_started_replan_places_the_goal_where_the_previous_plan_arrived():
    spec = PlannerSpec(
        horizon=8, goal_key="desired_goal", replan_every=2, warm_start=1, goal_arrival=0.05
    )
    assert PlannerSpec.from_dict(spec.to_dict()) == spec
    planner = make_planner(spec, "diffuser", _model(num_steps=3))
    assert planner.proposal.goal_arrival == 0.05
    goal = torch.tensor([[0.6, 0.0]])
    td = TensorDict(
        {
            "observation": torch.zeros(1, 4),
            "desired_goal": goal,
            "is_init": torch.ones(1, 1, dtype=torch.bool),
        },
        [1],
    )
    td = planner(td)  # from noise: the goal at s_{H-1}
    first = planner.layout.unpack(td["planner", "trajectory"])[0][0]
    torch.testing.assert_close(first[7], torch.tensor([0.6, 0.0, 0.0, 0.0]))
    # the first plan comes within 0.05 of the goal at 7 (or sooner, if the untrained model's plan
    # passes by it): the agent, still at s_0 (no env here), is given all of that
    near = (first[:, :2] - goal).norm(dim=-1) < 0.05
    arrival = int(near.to(torch.uint8).argmax())
    here = int((first[: arrival + 1, :2] - td["observation"][0, :2]).norm(dim=-1).argmin())
    expected = max(1, arrival - here)
    td = step_mdp(td, keep_other=True)
    td["is_init"] = torch.zeros(1, 1, dtype=torch.bool)
    td = step_mdp(planner(td), keep_other=True)  # step 1 of the plan: no replan yet
    td = planner(td)  # step 2: the warm-started replan
    second = planner.layout.unpack(td["planner", "trajectory"])[0][0]
    held = torch.tensor([0.6, 0.0, 0.0, 0.0]).expand(8 - expected, 4)
    torch.testing.assert_close(second[expected:], held)
    assert not torch.allclose(second[expected - 1], held[0])
    from conftest import example_config

    cfg = example_config("dadp", ["planner.goal_arrival=0.5", "planner.warm_start=3"])
    assert planner_spec_of(cfg).goal_arrival == 0.5
    assert planner_spec_of(example_config("dadp", [])).goal_arrival is None  # the paper's


def test_a_goal_aware_plan_reaches_the_goal_at_its_index_and_holds_it():
    model = _model(num_steps=3)
    p = PlanProposal(model, horizon=8, goal_speed=0.1, num_candidates=1)
    obs = torch.tensor([[0.0, 0.0, 0.2, 0.0], [0.0, 0.0, 0.0, 0.0]])
    goal = torch.tensor([[0.3, 0.0], [5.0, 0.0]])  # 3 steps away; beyond the horizon
    torch.manual_seed(0)
    plans = p(obs, goal)
    states = p.layout.unpack(plans)[0]
    held = torch.tensor([0.3, 0.0, 0.0, 0.0])  # (x, y, 0, 0): at the goal, at rest
    torch.testing.assert_close(states[0, 3:], held.expand(5, 4))
    assert not torch.allclose(states[0, 1:3], held.expand(2, 4))
    torch.testing.assert_close(states[1, 7], torch.tensor([5.0, 0.0, 0.0, 0.0]))
    assert not torch.allclose(states[1, 6], torch.tensor([5.0, 0.0, 0.0, 0.0]))
    torch.testing.assert_close(states[:, 0], obs)


def test_goal_aware_replanning_in_the_planner_and_the_spec():
    spec = PlannerSpec(
        horizon=8,
        goal_key="desired_goal",
        replan_every=2,
        warm_start=1,
        goal_speed=0.1,
        goal_hold=0.05,
    )
    assert PlannerSpec.from_dict(spec.to_dict()) == spec
    planner = make_planner(spec, "diffuser", _model(num_steps=3))
    assert (planner.proposal.goal_speed, planner.proposal.goal_hold) == (0.1, 0.05)
    # the app's config names them under planner: (config.yaml's keys, read by from_config)
    from conftest import example_config

    cfg = example_config("dadp", ["planner.goal_hold=0.05", "planner.goal_speed=0.1"])
    assert planner_spec_of(cfg).goal_speed == 0.1
    assert planner_spec_of(example_config("dadp", [])).goal_hold is None  # the paper's
    assert planner_spec_of(cfg).goal_hold == 0.05
    # near the goal every replan (warm-started too) holds the goal from s_1 on
    td = TensorDict(
        {
            "observation": torch.tensor([[0.0, 0.0, 0.1, 0.0]]),
            "desired_goal": torch.tensor([[0.02, 0.0]]),
            "is_init": torch.ones(1, 1, dtype=torch.bool),
        },
        [1],
    )
    for _ in range(4):
        td = planner(td)
        states = planner.layout.unpack(td["planner", "trajectory"])[0]
        torch.testing.assert_close(states[0, 1:], torch.tensor([0.02, 0.0, 0.0, 0.0]).expand(7, 4))
        td = step_mdp(td, keep_other=True)
        td["is_init"] = torch.zeros(1, 1, dtype=torch.bool)


# ---------------------------------------------------------------------------
# training options


def test_transition_weights_scale_the_loss_of_their_index():
    model = _model()
    batch = TensorDict(
        {"observation": torch.randn(3, 8, 4), "action": torch.randn(3, 8, 2)}, [3, 8]
    )

    def loss(**kw):
        torch.manual_seed(1)  # the same steps and noise
        return DiffusionLoss(model, action_weight=1.0, **kw)(batch)["loss_diffusion"]

    base = loss()
    # closed form: the per-entry errors at index 1 (and H-2) enter with the factor
    torch.manual_seed(1)
    plain = DiffusionLoss(model, action_weight=1.0, reduction="none")
    w = plain.loss_weights(8)
    assert torch.equal(w, torch.ones(8, 6).index_put_((torch.tensor([0]),), w[0]))
    w1 = DiffusionLoss(
        model, first_transition_weight=3.0, last_transition_weight=0.0, action_weight=1.0
    ).loss_weights(8)
    assert torch.equal(w1[1], 3 * w[1]) and torch.equal(w1[6], torch.zeros(6))
    assert torch.equal(w1[[0, 2, 3, 4, 5, 7]], w[[0, 2, 3, 4, 5, 7]])
    zero_first, zero_last = loss(first_transition_weight=0.0), loss(last_transition_weight=0.0)
    tripled = loss(first_transition_weight=3.0)
    # loss = (rest + e1) with e1 the index-1 part: tripled - base == 2 * (base - zero_first)
    torch.testing.assert_close(tripled - base, 2 * (base - zero_first))
    assert zero_last < base
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="first_transition_weight must be a finite"):
            DiffusionLoss(model, first_transition_weight=bad)


def test_start_relative_plans_start_as_s0_and_round_trip(tmp_path):
    model = _model(prediction_type="sample", start_relative=True)
    assert model.hparams["start_relative"] is True
    assert "start_relative" not in _model(prediction_type="sample").hparams  # the paper's record
    for p in model.denoiser.parameters():  # f = 0: the prediction is s_0 at every index
        torch.nn.init.zeros_(p)
    x = torch.randn(2, 8, 6)
    out = model(x, torch.zeros(2, dtype=torch.long))
    obs, act = model.layout.unpack(out)
    torch.testing.assert_close(obs, model.layout.unpack(x)[0][:, :1].expand(2, 8, 4))
    assert torch.equal(act, torch.zeros(2, 8, 2))
    # sampling runs through the offsets too: an untrained (zero) model plans to stay at s_0
    s0 = torch.tensor([[0.3, -0.2, 0.1, 0.0]])
    plan = model.sample(horizon=8, observation=s0).trajectory
    torch.testing.assert_close(model.layout.unpack(plan)[0][0], s0.expand(8, 4))
    path = save_diffusion_checkpoint(tmp_path / "d.pt", model)
    loaded, _, _ = load_diffusion_checkpoint(path)
    assert loaded.start_relative and torch.equal(loaded(x, torch.zeros(2, dtype=torch.long)), out)
    with pytest.raises(ValueError, match="start_relative=True needs prediction_type='sample'"):
        _model(prediction_type="epsilon", start_relative=True)


def test_start_relative_model_fits_a_batch():
    model = _model(prediction_type="sample", start_relative=True)
    loss = DiffusionLoss(model, action_weight=1.0)
    torch.manual_seed(0)
    batch = TensorDict(
        {"observation": torch.randn(4, 8, 4) * 0.3, "action": torch.randn(4, 8, 2) * 0.3}, [4, 8]
    )
    opt = torch.optim.Adam(loss.parameters(), lr=3e-3)

    def fixed():  # the same noise levels and noise at every evaluation
        with torch.no_grad(), torch.random.fork_rng():
            torch.manual_seed(123)
            return sum(float(loss(batch)["loss_diffusion"]) for _ in range(8)) / 8

    first = fixed()
    for _ in range(200):
        opt.zero_grad()
        loss(batch)["loss_diffusion"].backward()
        opt.step()
    assert fixed() < 0.35 * first  # through the offsets: the noisy levels keep a floor
