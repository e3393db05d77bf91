"""DADPPlanner as a TorchRL policy: rollouts on PointMaze and Hopper, batches, resets, bounds."""

from __future__ import annotations

import pytest
import torch
from conftest import planner_spec_of
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from torchrl_dadp.data import GaussianNormalizer
from torchrl_dadp.envs import make_locomotion_env, make_maze2d_env
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    make_guide,
    make_planner,
)
from torchrl_dadp.normalization import Normalization


def _parts(obs_dim, act_dim, horizon=8, num_steps=4):
    torch.manual_seed(0)
    layout = TransitionLayout(obs_dim, act_dim)
    model = TrajectoryDiffusion(
        TemporalUnet(layout.transition_dim, dim=8, dim_mults=(1, 2)), layout, num_steps=num_steps
    )
    J = ReturnPredictor(layout.transition_dim, horizon, dim=8, dim_mults=(1, 4))
    energy = DynamicsEnergy(
        ForwardDynamicsVAE(obs_dim, act_dim, hidden_dim=32, latent_dim=8), layout
    )
    return model, J, energy


def _replan_steps(starts, every):
    """The plan step of each env step: a new plan every ``every`` steps, and at once at each
    episode start."""
    want, k = [], 0
    for start in starts:
        k = 0 if start or k == every else k
        want.append(k)
        k += 1
    return want


def test_pointmaze_rollout_tracks_goal_conditioned_plan():
    model, _, _ = _parts(4, 2)
    obs_norm = GaussianNormalizer(torch.zeros(4), torch.full((4,), 2.0))
    planner = DADPPlanner(
        model,
        horizon=8,
        num_candidates=2,
        replan_every=None,
        action_mode="track",
        normalization=Normalization(observation=obs_norm),
        goal_key="desired_goal",
    )
    env = make_maze2d_env("umaze", seed=0)
    env.append_transform(planner.make_tensordict_primer())
    td = env.rollout(12, policy=planner)
    env.close()
    assert td.shape == (12,)
    assert td["action"].abs().max() <= 1.0
    plan = td["planner", "trajectory"]
    obs_slice = model.layout.observation_slice
    first_plan = plan[0, :, obs_slice]
    torch.testing.assert_close(
        first_plan[0], td["observation"][0], atol=1e-5, rtol=0
    )  # s_0 = current state
    torch.testing.assert_close(
        first_plan[-1, :2], td["desired_goal"][0], atol=1e-5, rtol=0
    )  # s_T = goal
    torch.testing.assert_close(first_plan[-1, 2:], torch.zeros(2), atol=1e-5, rtol=0)
    # planned once: the same plan all episode, steps counting up
    assert torch.equal(plan[5], plan[0])
    assert td["planner", "step"].squeeze(-1).tolist() == list(range(12))
    # Diffuser's tracking rule on the second step
    nxt = first_plan[2]
    want = (nxt[:2] - td["observation"][1, :2]) + (nxt[2:] - td["observation"][1, 2:])
    torch.testing.assert_close(td["action"][1], want.clamp(-1, 1), atol=1e-5, rtol=0)


@pytest.mark.parametrize("variant", ["diffuser", "dadp-f"])
def test_hopper_closed_loop_with_guidance_and_ranking(variant):
    model, J, energy = _parts(11, 3)
    guide, pre = make_guide(variant, return_predictor=J, forward_energy=energy, lam=0.9, beta=0.1)
    planner = DADPPlanner(
        model, horizon=8, guide=guide, pre_guide=pre, return_predictor=J, num_candidates=4
    )
    # guided (dadp-f: β_F > 0 on E^F) and ranked (J ranks 4 candidates; diffuser: J alone)
    assert planner.proposal.num_candidates == 4 and planner.proposal.return_predictor is J
    if variant == "dadp-f":
        assert planner.guide is not None and planner.guide.beta_forward == 0.1
    else:
        assert planner.guide is None or planner.guide.beta_forward == 0.0
    env = make_locomotion_env("Hopper-v5", seed=0)
    td = env.rollout(6, policy=planner)
    env.close()
    assert (td["planner", "step"] == 0).all()  # replans every step
    obs_plan, act_plan = model.layout.unpack(td["planner", "trajectory"])
    torch.testing.assert_close(obs_plan[:, 0], td["observation"], atol=1e-5, rtol=0)
    torch.testing.assert_close(td["action"], act_plan[:, 0].clamp(-1, 1))


def test_open_loop_every_k_steps_and_reset_at_episode_start():
    model, _, _ = _parts(11, 3)
    planner = DADPPlanner(model, horizon=8, num_candidates=2, replan_every=4)
    env = make_locomotion_env("Hopper-v5", seed=1)
    env.append_transform(planner.make_tensordict_primer())
    td = env.rollout(30, policy=planner, break_when_any_done=False)
    env.close()
    steps = td["planner", "step"].squeeze(-1).tolist()
    starts = td["is_init"].squeeze(-1).tolist()
    assert sum(starts) >= 2  # Hopper falls within 30 random-plan steps: a reset mid-rollout
    assert steps == _replan_steps(starts, 4)
    plans = td["planner", "trajectory"]
    assert torch.equal(plans[1], plans[0]) and not torch.equal(plans[4], plans[0])
    # the plan travels in the TensorDict: mid-plan it continues, at is_init it is replaced
    mid = td[2].clone()
    mid = step_mdp(mid)  # the state after step 2: step 3 of plan 0
    for is_init, step in ((False, 3), (True, 0)):
        state = mid.clone().set("is_init", torch.tensor([is_init]))
        out = planner(state)
        assert out["planner", "step"].item() == step
        assert torch.equal(out["planner", "trajectory"], plans[0]) is (not is_init)


def test_parallel_env_batch():
    from functools import partial

    from torchrl.envs import ParallelEnv

    model, _, _ = _parts(11, 3)
    planner = DADPPlanner(model, horizon=8, num_candidates=2)
    env = ParallelEnv(2, partial(make_locomotion_env, "Hopper-v5"))
    env.set_seed(0)
    try:
        td = env.rollout(4, policy=planner)
    finally:
        env.close()
    assert td.batch_size == (2, 4)
    assert td["planner", "trajectory"].shape == (2, 4, 8, 14)
    obs_plan, _ = model.layout.unpack(td["planner", "trajectory"])
    torch.testing.assert_close(obs_plan[:, :, 0], td["observation"], atol=1e-5, rtol=0)


def test_collector():
    """Batches of 5 frames, a plan every 2 steps: plans run on across batch edges (steps 4 -> 5,
    14 -> 15 are inside one plan), and a new episode starts its own plan at once."""
    from torchrl.collectors import Collector

    model, _, _ = _parts(11, 3)
    planner = DADPPlanner(model, horizon=8, num_candidates=2, replan_every=2)
    collector = Collector(
        lambda: make_locomotion_env("Hopper-v5"),
        planner,
        frames_per_batch=5,
        total_frames=20,
        auto_register_policy_transforms=True,  # the planner's primer on the collector's env
    )
    batches = [b for b in collector]
    collector.shutdown()
    assert len(batches) == 4 and batches[0]["action"].shape[-1] == 3
    steps = torch.cat([b["planner", "step"].reshape(-1) for b in batches]).tolist()
    starts = torch.cat([b["is_init"].reshape(-1) for b in batches]).tolist()
    plans = torch.cat([b["planner", "trajectory"] for b in batches])
    assert steps == _replan_steps(starts, 2)
    continued = [i for i in (5, 15) if steps[i] == 1]  # a batch's first step inside a plan
    assert continued, "no plan ran across a batch edge"
    for i in continued:
        assert torch.equal(plans[i], plans[i - 1])  # the plan came with the collector's state


def test_diverged_model_falls_back_within_bounds():
    model, _, _ = _parts(11, 3)
    with torch.no_grad():
        model.denoiser.final_conv[1].bias.fill_(float("inf"))
    planner = DADPPlanner(model, horizon=8, num_candidates=2, action_low=-0.5, action_high=0.5)
    with pytest.warns(RuntimeWarning, match="non-finite action"):
        td = planner(TensorDict({"observation": torch.zeros(2, 11)}, [2]))
    assert torch.equal(td["action"], torch.zeros(2, 3)) and planner.fallbacks == 2


def test_bounds_from_the_env_action_spec():
    from torchrl.data import Bounded

    model, _, _ = _parts(11, 3)
    spec = Bounded(torch.tensor([-0.1, -0.2, -0.3]), torch.tensor([0.1, 0.2, 0.3]), (3,))
    planner = DADPPlanner(model, horizon=8, num_candidates=2, action_spec=spec)
    action = planner(TensorDict({"observation": torch.randn(4, 11) * 5}, [4]))["action"]
    assert (action.abs() <= torch.tensor([0.1, 0.2, 0.3]) + 1e-7).all()


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"replan_every": 20}, r"replan_every must be in \[1, horizon=8\], got 20"),
        ({"replan_every": 0}, r"replan_every must be in \[1, horizon=8\], got 0"),
        ({"num_candidates": 0}, "must be >= 1"),
        ({"action_mode": "teleport"}, "action_mode"),
        ({"action_mode": "follow", "lookahead": -1.0}, "lookahead"),
        ({"horizon": 7}, "not divisible"),
    ],
)
def test_bad_planner_arguments(kwargs, match):
    model, _, _ = _parts(11, 3)
    args = {"horizon": 8, **kwargs}
    with pytest.raises(ValueError, match=match):
        DADPPlanner(model, **args)


def test_evaluator_scores_and_inconsistency(tmp_path):
    from torchrl_dadp.envs import (
        MAZES,
        evaluate_policy,
        plan_inconsistency,
        plot_inconsistency,
        plot_maze_plans,
        with_policy_state,
    )

    model, _, _ = _parts(4, 2)
    planner = DADPPlanner(
        model,
        horizon=8,
        num_candidates=2,
        replan_every=4,
        action_mode="plan",
        goal_key="desired_goal",
    )
    env = make_maze2d_env("umaze", seed=0, max_episode_steps=20)
    summary, episodes = evaluate_policy(
        env, planner, num_episodes=3, max_steps=20, score_name="maze2d-umaze-pointmaze", seed=0
    )
    assert summary["episodes"] == 3 and episodes["episode_length"].tolist() == [20, 20, 20]
    # the summary recomputed by hand from the episode returns and our env's reference returns
    from torchrl_dadp.data import reference_score

    rewards = episodes["episode_reward"].reshape(-1).double()
    ref = reference_score("maze2d-umaze-pointmaze")
    by_hand = 100 * (rewards - ref.min) / (ref.max - ref.min)
    assert summary["scores"] == pytest.approx(by_hand.tolist())
    assert summary["score_mean"] == pytest.approx(by_hand.mean().item())
    assert summary["score_se"] == pytest.approx(by_hand.std().item() / 3**0.5)
    assert summary["return_mean"] == pytest.approx(rewards.mean().item())
    # E_eval: planned vs executed next states (executed actions are the planned ones)
    rollout = with_policy_state(env, planner).rollout(8, policy=planner)
    err = plan_inconsistency(rollout, model.layout)
    obs_plan, _ = model.layout.unpack(rollout["planner", "trajectory"][0])
    assert err[0].item() == pytest.approx(
        (obs_plan[1] - rollout["next", "observation"][0]).norm().item(), rel=1e-5
    )
    assert rollout["planner", "inconsistency"].shape == (8, 1)
    a = plot_maze_plans(rollout, MAZES["umaze"], model.layout, tmp_path / "plans.png")
    b = plot_inconsistency({"diffuser": err.tolist()}, tmp_path / "eval.png")
    assert a.stat().st_size > 1000 and b.stat().st_size > 1000
    env.close()


def test_follow_mode_pd_towards_the_point_ahead_on_the_path():
    model, _, _ = _parts(4, 2, horizon=8)
    planner = DADPPlanner(
        model, horizon=8, action_mode="follow", lookahead=0.25, follow_gains=(10.0, 1.0)
    )
    planned = torch.zeros(1, 8, 4)
    planned[0, :, 0] = torch.arange(8) * 0.1  # x = 0, 0.1, ..., 0.7 along y = 0
    plan = model.layout.pack(planned, torch.zeros(1, 8, 2))
    rule, step = planner.action_rule, torch.zeros(1, dtype=torch.long)
    progress = torch.zeros(1, dtype=torch.long)
    obs = torch.tensor([[0.3, 0.0, 0.5, 0.0]])  # at x = 0.3 moving with vx = 0.5
    # nearest planned point is index 3; the first point >= 0.25 beyond it is x = 0.6 (index 6)
    action, progress = rule(obs, plan, step, progress)
    assert torch.allclose(action, torch.tensor([[10.0 * (0.6 - 0.3) - 0.5, 0.0]]), atol=1e-5)
    assert int(progress) == 3
    # progress never goes back: pushed back to x = 0, it still heads to a point beyond index 3
    action, progress = rule(torch.tensor([[0.0, 0.0, 0.0, 0.0]]), plan, step, progress)
    assert int(progress) == 3
    assert torch.allclose(action, torch.tensor([[10.0 * 0.4, 0.0]]), atol=1e-5)
    # at the end of the path: hold its last point
    action, progress = rule(torch.tensor([[0.7, 0.0, 0.0, 0.0]]), plan, step, progress)
    assert int(progress) == 7 and torch.allclose(action, torch.zeros(1, 2), atol=1e-5)


def test_follow_mode_rollout_on_pointmaze_resets_progress():
    model, _, _ = _parts(4, 2, horizon=8)
    env = make_maze2d_env("umaze", max_episode_steps=12, seed=0)
    planner = DADPPlanner(
        model,
        horizon=8,
        num_candidates=1,
        replan_every=4,
        action_mode="follow",
        goal_key="desired_goal",
    )
    env.append_transform(planner.make_tensordict_primer())
    rollout = env.rollout(12, policy=planner)
    env.close()
    steps = rollout["planner", "step"].squeeze(-1).tolist()
    assert steps == [0, 1, 2, 3] * 3
    assert (rollout["action"].abs() <= 1.0).all()


def test_warm_start_replans_from_the_shifted_previous_plan():
    model, _, _ = _parts(4, 2, horizon=8, num_steps=8)
    calls = []
    inner = model.sample

    def spy(**kwargs):
        calls.append((kwargs.get("init"), kwargs.get("start_step")))
        return inner(**kwargs)

    model.sample = spy

    class FirstEntryJ(torch.nn.Module):  # any J: candidates are sampled only when ranked
        def forward(self, x, t):
            return x[..., 0, 0]

    planner = DADPPlanner(
        model,
        horizon=8,
        num_candidates=2,
        replan_every=3,
        warm_start=2,
        return_predictor=FirstEntryJ(),
    )
    td = TensorDict(
        {"observation": torch.zeros(1, 4), "is_init": torch.ones(1, 1, dtype=torch.bool)}, [1]
    )
    td = planner(td)
    first = planner.proposal.normalize_plans(td["planner", "trajectory"])
    td = step_mdp(td)
    td["is_init"] = torch.zeros(1, 1, dtype=torch.bool)
    for _ in range(3):
        td = step_mdp(planner(td))
    assert [c[1] for c in calls] == [None, 2]  # episode start from noise, replanning warm
    init = calls[1][0]
    assert init.shape == (2, 8, 6)  # one copy per candidate
    # shifted by the 3 executed steps, the last state held
    assert torch.equal(init[0, :5], first[0, 3:]) and torch.equal(
        init[0, 5:], first[0, 7:].expand(3, 6)
    )
    # warm starting runs warm_start + 1 denoiser calls instead of N
    count = {"n": 0}
    denoiser = model.denoiser.forward

    def counting(*args, **kwargs):
        count["n"] += 1
        return denoiser(*args, **kwargs)

    model.denoiser.forward = counting
    model.sample = inner
    inner(horizon=8, observation=torch.zeros(1, 4), init=first, start_step=2)
    assert count["n"] == 3
    with pytest.raises(ValueError, match="warm_start must be a diffusion step"):
        DADPPlanner(model, horizon=8, warm_start=8)
    with pytest.raises(ValueError, match="init has shape"):
        inner(horizon=8, observation=torch.zeros(1, 4), init=first[:, :4], start_step=2)


def test_evaluation_sharded_over_processes():
    import functools

    from torchrl_dadp.envs import evaluate_policy

    model, _, _ = _parts(4, 2, horizon=8)
    planner = DADPPlanner(
        model,
        horizon=8,
        num_candidates=1,
        replan_every=4,
        action_mode="follow",
        goal_key="desired_goal",
    )
    make_env = functools.partial(make_maze2d_env, "umaze", max_episode_steps=20)
    sizes, plan = [], planner.proposal.forward
    planner.proposal.forward = lambda obs, goal, init=None: (
        sizes.append(len(obs)) or plan(obs, goal, init)
    )
    summary, episodes = evaluate_policy(
        make_env,
        planner,
        num_episodes=4,
        max_steps=20,
        score_name="maze2d-umaze-pointmaze",
        num_workers=2,
    )
    assert summary["episodes"] == 4 and episodes["episode_length"].reshape(-1).tolist() == [20] * 4
    assert sizes[0] == 2  # one batched plan call for both workers' first steps
    assert len(sizes) <= 4 * 20 // 4  # plans carried between steps (every 4 steps at most)
    with pytest.raises(ValueError, match="callable that builds one env"):
        evaluate_policy(
            make_env(), planner, num_episodes=1, max_steps=5, score_name="x", num_workers=2
        )
    with pytest.raises(ValueError, match="num_workers must be >= 1"):
        evaluate_policy(
            make_env, planner, num_episodes=1, max_steps=5, score_name="x", num_workers=0
        )


def _tiny_planner(env=None):
    torch.manual_seed(0)
    model = TrajectoryDiffusion(
        TemporalUnet(6, dim=8, dim_mults=(1, 2)), TransitionLayout(4, 2), num_steps=4
    )
    return DADPPlanner(
        model,
        horizon=8,
        num_candidates=1,
        replan_every=4,
        action_mode="follow",
        goal_key="desired_goal",
    )


def test_pool_moments_matches_the_concatenated_sample():
    import numpy as np

    from torchrl_dadp.envs.statistics import pool_moments

    rng = np.random.default_rng(0)
    groups = [rng.normal(size=n) for n in (3, 5, 4)]
    mean, se = pool_moments(
        [g.mean() for g in groups], [g.std(ddof=1) for g in groups], [len(g) for g in groups]
    )
    allv = np.concatenate(groups)
    assert mean == pytest.approx(allv.mean()) and se == pytest.approx(
        allv.std(ddof=1) / np.sqrt(12)
    )


def test_evaluation_sharded_over_evaluator_processes():
    import functools

    from torchrl_dadp.envs import evaluate_policy_sharded

    make_env = functools.partial(
        make_maze2d_env, "umaze", max_episode_steps=20, reward_type="dense"
    )
    out = evaluate_policy_sharded(
        make_env, _tiny_planner, num_workers=2, num_episodes=3, score_name="maze2d-umaze-pointmaze"
    )
    assert out["episodes"] == 3 and out["workers"] == 2
    assert out["score_se"] > 0  # dense exp(-d): the three starts differ
    # the pooled score: the three episodes' scores by hand (our env's references), pooled
    from torchrl_dadp.data import reference_score

    ref = reference_score("maze2d-umaze-pointmaze")
    assert out["score_mean"] == pytest.approx(
        100 * (out["return_mean"] - ref.min) / (ref.max - ref.min)
    )
    with pytest.raises(ValueError, match="num_workers <= num_episodes"):
        evaluate_policy_sharded(
            make_env, _tiny_planner, num_workers=3, num_episodes=2, score_name="x"
        )


def test_deterministic_interaction_gives_the_same_action_for_the_same_input():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    model, _, _ = _parts(11, 3)
    planner = DADPPlanner(model, horizon=8, num_candidates=1, seed=3)
    td = TensorDict({"observation": torch.randn(2, 11)}, [2])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = planner(td.clone())["action"]
        torch.randn(5)  # the global RNG moves: no effect on a deterministic plan
        b = planner(td.clone())["action"]
    assert torch.equal(a, b)
    other = DADPPlanner(model, horizon=8, num_candidates=1, seed=4)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert not torch.equal(other(td.clone())["action"], a)  # the seed is the noise
    with set_exploration_type(ExplorationType.RANDOM):
        c, d = planner(td.clone())["action"], planner(td.clone())["action"]
    assert not torch.equal(c, d)  # sampling: fresh noise every plan


def test_a_second_rollout_starts_its_own_plan():
    """The module keeps no plan: a new rollout (reset, the primer's step -1) plans afresh, and under
    a deterministic interaction type two seeded rollouts are identical."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    model, _, _ = _parts(11, 3)
    planner = DADPPlanner(model, horizon=8, num_candidates=1, replan_every=None)
    env = make_locomotion_env("Hopper-v5", seed=0)
    env.append_transform(planner.make_tensordict_primer())
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        env.set_seed(0)
        first = env.rollout(3, policy=planner)
        env.set_seed(0)
        second = env.rollout(3, policy=planner)
    env.close()
    assert second["planner", "step"].reshape(-1).tolist() == [0, 1, 2]
    assert torch.equal(first["action"], second["action"])
    assert torch.equal(first["planner", "trajectory"], second["planner", "trajectory"])


def test_primer_specs_and_state_keys_are_private():
    model, _, _ = _parts(4, 2, horizon=8)
    planner = DADPPlanner(model, horizon=8, replan_every=4, action_mode="follow")
    env = make_maze2d_env("umaze", seed=0)
    env.append_transform(planner.make_tensordict_primer())
    td = env.reset()
    assert td["planner", "_step"].item() == -1 and td["planner", "_plan"].shape == (8, 6)
    assert all(k[-1].startswith("_") for k in planner.state_keys.values())
    env.close()


def test_best_of_k_keeps_the_candidate_j_ranks_highest():
    """The plan executed is the argmax of J over the K candidates of its own env, not the first."""
    model, _, _ = _parts(11, 3)
    samples = []
    sample = model.sample
    model.sample = lambda **kw: samples.append(sample(**kw)) or samples[-1]

    class SecondActionJ(torch.nn.Module):  # J(τ) = the first planned action's second entry
        def forward(self, x, t):
            return x[..., 0, 1]

    planner = DADPPlanner(model, horizon=8, return_predictor=SecondActionJ(), num_candidates=5)
    td = planner(TensorDict({"observation": torch.randn(3, 11)}, [3]))
    candidates = samples[0].trajectory.reshape(3, 5, 8, 14)  # env-major, as repeat_interleave
    best = candidates[..., 0, 1].argmax(-1)
    assert best.unique().numel() > 1 or best[0] != 0  # the draw is not trivially the first
    chosen = candidates[torch.arange(3), best]
    torch.testing.assert_close(td["planner", "trajectory"], chosen)
    torch.testing.assert_close(td["action"], chosen[:, 0, :3].clamp(-1, 1))
    # without J (or a ranker) nothing chooses among candidates: one plan per env is sampled
    plain = DADPPlanner(model, horizon=8, num_candidates=5)
    samples.clear()
    out = plain(TensorDict({"observation": torch.randn(3, 11)}, [3]))
    assert plain.proposal.num_candidates == 1 and samples[0].trajectory.shape == (3, 8, 14)
    torch.testing.assert_close(out["planner", "trajectory"], samples[0].trajectory)


def test_diffuser_value_variant_plans_with_its_pre_guide():
    """``make_guide("diffuser-value")`` in the planner: the plan is the chain sampled with the
    pre-guide (same seeded noise), not the unguided one, and the pre-guide ran once per step."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    model, J, _ = _parts(11, 3)
    guide, pre = make_guide("diffuser-value", return_predictor=J, process=model.process)
    assert guide is None and pre is not None
    pre.scale, pre.t_stopgrad = 5.0, 0  # a visible shift at all 4 steps
    calls = []
    pre.register_forward_hook(lambda m, args, out: calls.append(int(args[1][0])))
    planner = DADPPlanner(model, horizon=8, pre_guide=pre, num_candidates=1, seed=7)
    obs = torch.randn(2, 11)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = planner(TensorDict({"observation": obs}, [2]))
    assert calls == [3, 2, 1, 0]
    with torch.no_grad():
        want = model.sample(
            horizon=8, observation=obs, pre_guide=pre, generator=torch.Generator().manual_seed(7)
        ).trajectory
        plain = model.sample(
            horizon=8, observation=obs, generator=torch.Generator().manual_seed(7)
        ).trajectory
    torch.testing.assert_close(td["planner", "trajectory"], want)
    assert (want - plain).abs().max() > 1e-2


def test_plan_inconsistency_compares_each_step_with_its_planned_next_state():
    """E_eval per step (Eq. 9) beyond the first: at step k the plan made at the last replanning,
    advanced by ``step_k`` executed steps, predicts ``s_{step_k + 1}`` (the plan's last state once
    it runs out); batched ``[B, T]`` rollouts index each row on its own."""
    from torchrl_dadp.envs import plan_inconsistency

    layout = TransitionLayout(2, 1)
    B, T, H = 2, 7, 4
    torch.manual_seed(0)
    plans = torch.randn(B, T, H, 3)
    steps = torch.tensor(
        [[0, 1, 2, 3, 0, 1, 2], [0, 1, 0, 1, 2, 3, 3]]
    )  # 3, 3: past the plan's end
    next_obs = torch.randn(B, T, 2)
    td = TensorDict(
        {
            ("planner", "trajectory"): plans,
            ("planner", "step"): steps.unsqueeze(-1),
            ("next", "observation"): next_obs,
        },
        [B, T],
    )
    err = plan_inconsistency(td, layout)
    obs_plan, _ = layout.unpack(plans)
    want = torch.stack(
        [
            torch.stack(
                [
                    (obs_plan[b, k, min(int(steps[b, k]) + 1, H - 1)] - next_obs[b, k]).norm()
                    for k in range(T)
                ]
            )
            for b in range(B)
        ]
    )
    torch.testing.assert_close(err, want)
    torch.testing.assert_close(td["planner", "inconsistency"].squeeze(-1), want)


def test_one_set_of_planner_defaults():
    """Every constructor that takes a planner setting defaults it as PlannerSpec does: both read
    ``torchrl_dadp.modules.defaults.PLANNER`` (a literal typed in one of them fails here)."""
    import dataclasses
    import inspect

    from torchrl_dadp.modules import DADPGuide, PlannerSpec, PlanProposal, make_action_rule
    from torchrl_dadp.modules.guidance import make_guide

    spec = {
        f.name: f.default
        for f in dataclasses.fields(PlannerSpec)
        if f.default is not dataclasses.MISSING
    }
    aliases = {"target": "guide_target"}
    checked = 0
    for fn, renamed in (
        (PlanProposal.__init__, {}),
        (DADPPlanner.__init__, {}),
        (make_action_rule, {}),
        (make_guide, aliases),
        # the guide's beta_forward / beta_inverse are the weights themselves (make_guide resolves
        # the spec's None to beta), so they are not compared with the spec's None
        (DADPGuide.__init__, {"target": "guide_target", "beta_forward": "", "beta_inverse": ""}),
    ):
        for name, p in inspect.signature(fn).parameters.items():
            key = renamed.get(name, name)
            if key in spec and p.default is not inspect.Parameter.empty:
                assert p.default == spec[key], (fn.__qualname__, name, p.default, spec[key])
                checked += 1
    assert checked >= 25


def test_spec_from_an_app_config():
    from torchrl_dadp.modules import PlannerSpec

    cfg = {
        "data": {"horizon": 32},
        "env": {"kind": "maze2d"},
        "planner": {
            "num_candidates": 4,
            "replan_every": 8,
            "action_mode": "follow",
            "follow_gains": [5.0, 0.5],
            "lookahead": 0.5,
            "warm_start": None,
            "sampler": "ddim",
            "num_sample_steps": 3,
        },
        "guidance": {
            "alpha": 1.0,
            "lam": 0.9,
            "beta": 0.2,
            "beta_forward": 1.0,
            "beta_inverse": None,
        },
        "eval": {"seed": 7},
        "alignment": {"schedule": "gated", "gate_steps": 2},
    }
    spec = planner_spec_of(cfg)
    assert spec == PlannerSpec(
        horizon=32,
        goal_key="desired_goal",
        num_candidates=4,
        replan_every=8,
        action_mode="follow",
        follow_gains=(5.0, 0.5),
        lookahead=0.5,
        sampler="ddim",
        num_sample_steps=3,
        seed=7,
        lam=0.9,
        beta=0.2,
        beta_forward=1.0,
        schedule="gated",
        gate_steps=2,
    )
    with pytest.raises(ValueError, match=r"unknown entries \['depth'\]"):
        planner_spec_of({**cfg, "alignment": {"depth": 3}})
    with pytest.raises(KeyError, match="no 'guidance' section"):
        planner_spec_of({k: v for k, v in cfg.items() if k != "guidance"})


def test_actions_goals_and_ranking_against_an_independent_computation():
    """The planner's plan, action and ranking, recomputed by hand under normalizers that are not
    the identity (a Gaussian one with non-zero means for the states, a limits one for the
    actions): normalize s_0 and the zero-padded goal, sample K guided plans with the planner's
    seed, rank them by J, de-normalize the best, execute its first action within the bounds."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_dadp.data import LimitsNormalizer

    model, J, energy = _parts(4, 2)
    layout = model.layout
    obs_loc, obs_scale = torch.tensor([1.0, -2.0, 0.5, 0.3]), torch.tensor([2.0, 3.0, 0.5, 1.5])
    act_loc, act_scale = torch.tensor([0.1, -0.2]), torch.tensor([0.5, 0.8])
    norm = Normalization(
        observation=GaussianNormalizer(obs_loc, obs_scale),
        action=LimitsNormalizer(act_loc, act_scale),
    )
    guide, _ = make_guide("dadp-f", return_predictor=J, forward_energy=energy, lam=1.0, beta=0.5)
    k, seed = 3, 11
    planner = DADPPlanner(
        model,
        horizon=8,
        guide=guide,
        return_predictor=J,
        num_candidates=k,
        normalization=norm,
        goal_key="desired_goal",
        action_low=-0.4,
        action_high=0.4,
        seed=seed,
    )
    g = torch.Generator().manual_seed(3)
    obs = torch.randn(4, 4, generator=g) * 2
    goal = torch.randn(4, 2, generator=g)
    td = TensorDict(
        {"observation": obs, "desired_goal": goal, "is_init": torch.ones(4, 1, dtype=torch.bool)},
        [4],
    )
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = planner(td)

    # by hand
    obs_n = (obs - obs_loc) / obs_scale
    full = torch.zeros(4, 4)
    full[:, :2] = goal
    goal_n = (full - obs_loc) / obs_scale
    sampled = model.sample(
        horizon=8,
        observation=obs_n.repeat_interleave(k, 0),
        goal=goal_n.repeat_interleave(k, 0),
        guide=guide,
        generator=torch.Generator().manual_seed(seed),
    ).trajectory.reshape(4, k, 8, layout.transition_dim)
    with torch.no_grad():
        best = J(sampled, torch.zeros(4, k, dtype=torch.long)).argmax(-1)
    assert (best != 0).any(), "the ranking chose the first candidate everywhere: not exercised"
    s, a = layout.unpack(sampled[torch.arange(4), best])
    plan = layout.pack(s * obs_scale + obs_loc, a.clamp(-1, 1) * act_scale + act_loc)
    torch.testing.assert_close(out["planner", "trajectory"], plan, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(
        out["action"], (a[:, 0].clamp(-1, 1) * act_scale + act_loc).clamp(-0.4, 0.4)
    )
    planned_states, _ = layout.unpack(out["planner", "trajectory"])
    torch.testing.assert_close(planned_states[:, 0], obs, rtol=0, atol=1e-5)  # s_0: the agent's
    torch.testing.assert_close(planned_states[:, -1, :2], goal, rtol=0, atol=1e-5)  # s_T: goal
    torch.testing.assert_close(planned_states[:, -1, 2:], torch.zeros(4, 2), rtol=0, atol=1e-5)


def test_dadp_fi_through_the_spec_guides_with_both_energies():
    """``dadp-fi`` built by PlannerSpec: λJ − β_F E^F − β_I E^I with both VAEs, and its plans
    differ from dadp-f's and dadp-i's from the same noise."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_dadp.modules import InverseDynamicsVAE, PlannerSpec

    model, J, energy = _parts(4, 2)
    vaes = {
        "forward": energy.vae,
        "inverse": InverseDynamicsVAE(4, 2, hidden_dim=32, latent_dim=8),
    }
    spec = PlannerSpec(horizon=8, beta_forward=0.3, beta_inverse=0.2, alpha=1.0)
    planners = {
        v: make_planner(spec, v, model, None, vaes=vaes) for v in ("dadp-f", "dadp-i", "dadp-fi")
    }
    guide = planners["dadp-fi"].guide
    assert guide.forward_energy is not None and guide.inverse_energy is not None
    assert (guide.beta_forward, guide.beta_inverse) == (0.3, 0.2)
    td = TensorDict(
        {"observation": torch.randn(2, 4), "is_init": torch.ones(2, 1, dtype=torch.bool)}, [2]
    )
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        plans = {v: p(td.clone())["planner", "trajectory"] for v, p in planners.items()}
    assert not torch.allclose(plans["dadp-fi"], plans["dadp-f"])
    assert not torch.allclose(plans["dadp-fi"], plans["dadp-i"])


def test_a_state_outside_the_data_range_is_planned_from_as_it_is():
    """A ``limits`` normalizer clamps when it de-normalizes: without care a state beyond the
    data's range comes back as another s_0. The plan keeps the agent's s_0 and goal; entries
    inside the range are unchanged bit for bit."""
    from torchrl_dadp.data import LimitsNormalizer

    model, _, _ = _parts(4, 2)
    limits = LimitsNormalizer(torch.zeros(4), torch.ones(4))  # the data spans [-1, 1]
    planner = DADPPlanner(
        model,
        horizon=8,
        normalization=Normalization(observation=limits),
        goal_key="desired_goal",
    )
    obs = torch.tensor([[0.5, 3.0, -0.2, -7.0], [0.1, 0.2, 0.3, 0.4]])  # row 0 partly outside
    goal = torch.tensor([[2.5, 0.3], [0.5, -0.5]])
    td = TensorDict(
        {"observation": obs, "desired_goal": goal, "is_init": torch.ones(2, 1, dtype=torch.bool)},
        [2],
    )
    torch.manual_seed(0)
    plan = planner(td)["planner", "trajectory"]
    states, _ = model.layout.unpack(plan)
    assert torch.equal(states[:, 0], obs)  # s_0: the agent's, also at 3.0 and -7.0
    assert torch.equal(states[:, -1, :2], goal)  # the goal, also at 2.5
    assert states[:, 1:-1].abs().max() <= 1.0  # the model's own states stay in the data's range
