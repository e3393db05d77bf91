"""The simulator check of plans: a plan the simulator produced scores 0, a teleport through a wall does not."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_dadp.data import LimitsNormalizer
from torchrl_dadp.envs import (
    LocomotionSimulator,
    MazeSimulator,
    PlanRecorder,
    check_plans,
    evaluate_policy,
    make_maze2d_env,
    make_simulator,
    plot_plan_check,
)
from torchrl_dadp.envs.maze2d import make_maze2d_gym
from torchrl_dadp.modules import (
    DADPPlanner,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
)
from torchrl_dadp.normalization import Normalization

MAZE = TransitionLayout(4, 2)


def _maze_rollout(steps=40, seed=0):
    """(states [T+1, 4], actions [T, 2]) of the real U-Maze env under random actions."""
    env = make_maze2d_gym("umaze")
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    states, actions = [obs["observation"]], []
    for _ in range(steps):
        a = rng.uniform(-1, 1, size=2)
        obs, *_ = env.step(a)
        states.append(obs["observation"])
        actions.append(a)
    env.close()
    return np.array(states), np.array(actions)


def _plan(states, actions, layout):
    """A plan [1, T+1, D] holding (a_t, s_t) rows (the last action repeated)."""
    acts = np.concatenate([actions, actions[-1:]])
    return layout.pack(
        torch.as_tensor(states, dtype=torch.float64)[None],
        torch.as_tensor(acts, dtype=torch.float64)[None],
    )


def test_a_simulator_rollout_scores_zero():
    states, actions = _maze_rollout()
    sim = MazeSimulator("umaze")
    out = check_plans(_plan(states, actions, MAZE), sim, MAZE)
    sim.close()
    assert out["plans"] == 1 and out["transitions"] == 40
    assert out["sim_mse_raw"] < 1e-12 and out["sim_e_raw"] < 1e-10
    assert out["wall_state_share"] == 0.0 and out["wall_crossing_share"] == 0.0


def test_a_plan_through_the_wall_is_caught():
    """A straight line from the top-left cell to the bottom-left one, through U-Maze's inner wall."""
    y = torch.linspace(1.0, -1.0, 9, dtype=torch.float64)
    states = torch.stack(
        [torch.full_like(y, -1.0), y, torch.zeros_like(y), torch.zeros_like(y)], -1
    )
    plan = MAZE.pack(states[None], torch.zeros(1, 9, 2, dtype=torch.float64))
    sim = MazeSimulator("umaze")
    out = check_plans(plan, sim, MAZE)
    # two cells in 8 steps at zero velocity and action: each step is a 0.25 teleport (and a
    # state inside the wall is pushed out by the contact, which adds to it)
    assert out["sim_mse_raw"] > 0.9 * 0.25**2
    # y = 0.5, 0.25, 0, -0.25 lie in the wall cell (its square is [0.5, -0.5), top edge included)
    assert out["wall_state_share"] == pytest.approx(4 / 9)
    assert out["wall_crossing_share"] >= 2 / 8
    # a real rollout with one state moved across the wall: only that step and the next are off
    states_np, actions = _maze_rollout(steps=10)
    moved = states_np.copy()
    moved[5, :2] = [-1.0, 0.0]  # the middle of the inner wall
    out = check_plans(_plan(moved, actions, MAZE), sim, MAZE)
    sim.close()
    assert out["sim_mse_raw"] > 0.01 and out["wall_state_share"] == pytest.approx(1 / 11)


def test_normalized_units_and_vae_energies():
    states, actions = _maze_rollout()
    plan = _plan(states, actions, MAZE)
    obs_norm = LimitsNormalizer.fit(torch.as_tensor(states, dtype=torch.float32))
    act_norm = LimitsNormalizer.fit(torch.as_tensor(actions, dtype=torch.float32))
    shifted = plan.clone()
    shifted[0, 1:, MAZE.observation_slice] += 0.1  # every planned next state off by 0.1 per entry
    torch.manual_seed(0)
    energy = DynamicsEnergy(ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4), MAZE)
    sim = MazeSimulator("umaze")
    out = check_plans(
        shifted,
        sim,
        MAZE,
        normalization=Normalization(observation=obs_norm, action=act_norm),
        energies={"forward": energy},
    )
    sim.close()
    # limits normalization is affine: an offset of 0.1 per entry becomes `step` per entry
    step = (obs_norm.normalize(torch.full((4,), 0.1)) - obs_norm.normalize(torch.zeros(4))).double()
    first = step.pow(2).sum()  # transition 0: s_0 is exact, the target moved by 0.1
    assert out["sim_e_normalized"] >= float(first) - 1e-6
    # the first transition's share: s_0 is exact, so its error is the shifted target's alone
    assert out["sim_e_first_normalized"] == pytest.approx(float(first), rel=1e-4)
    normalized = MAZE.pack(
        obs_norm.normalize(MAZE.unpack(shifted.float())[0]),
        act_norm.normalize(MAZE.unpack(shifted.float())[1]),
    )
    with torch.no_grad():
        assert out["vae_e_forward"] == pytest.approx(float(energy(normalized)), rel=1e-5)
    with pytest.raises(ValueError, match="energies need the normalization"):
        check_plans(shifted, MazeSimulator("umaze"), MAZE, energies={"forward": energy})


def test_non_finite_plans_are_counted_not_simulated():
    states, actions = _maze_rollout(steps=10)
    plan = _plan(states, actions, MAZE).repeat(3, 1, 1)
    plan[1, 4, 0] = float("nan")
    sim = MazeSimulator("umaze")
    out = check_plans(plan, sim, MAZE)
    assert (out["plans"], out["non_finite_plans"]) == (2, 1) and out["sim_mse_raw"] < 1e-12
    with pytest.raises(ValueError, match="non-finite"):
        check_plans(plan[1:2], sim, MAZE)
    sim.close()


def test_hopper_rollout_scores_zero():
    env = gym.make("Hopper-v5")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    states, actions = [obs], []
    for _ in range(15):
        a = rng.uniform(-1, 1, size=3)
        obs, _, terminated, _, _ = env.step(a)
        states.append(obs)
        actions.append(a)
        if terminated:
            break
    env.close()
    layout = TransitionLayout(11, 3)
    sim = make_simulator("locomotion", "Hopper-v5")
    assert isinstance(sim, LocomotionSimulator)
    out = check_plans(_plan(np.array(states), np.array(actions), layout), sim, layout)
    sim.close()
    assert out["sim_mse_raw"] < 1e-12
    assert "wall_state_share" not in out
    with pytest.raises(ValueError, match="kind"):
        make_simulator("atari", "Pong")


def test_plan_recorder_collects_plans_and_episode_outcomes():
    torch.manual_seed(0)
    model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), MAZE, num_steps=3)
    planner = DADPPlanner(model, horizon=8, num_candidates=1, replan_every=4, action_mode="track")
    env = make_maze2d_env("umaze", seed=0)
    with PlanRecorder(planner) as record:
        evaluate_policy(
            env, planner, num_episodes=2, max_steps=10, score_name="maze2d-umaze-pointmaze"
        )
    env.close()
    assert record.plans.shape == (6, 8, 6)  # plans at steps 0, 4, 8 of each 10-step episode
    assert [e["steps"] for e in record.episodes] == [10, 10]
    assert planner._forward_hooks == {}  # the hook is removed

    # success and time to the goal from the steps the policy saw (synthetic steps, two envs)
    record = PlanRecorder(planner)

    def step(init, success, plan_step):
        return TensorDict(
            {
                "is_init": torch.tensor(init)[:, None],
                "success": torch.tensor(success),
                ("planner", "step"): torch.tensor(plan_step)[:, None],
                ("planner", "trajectory"): torch.zeros(2, 8, 6),
            },
            [2],
        )

    for td in (
        step([True, True], [False, False], [0, 0]),
        step([False, False], [False, True], [1, 1]),
        step([False, False], [True, True], [2, 2]),
        step([False, True], [True, False], [3, 0]),  # env 1 starts a new episode
    ):
        record._hook(planner, (), td)
    record._close_all()
    assert [(e["success"], e["time_to_goal"], e["steps"]) for e in record.episodes] == [
        (True, 1, 3),  # env 1's first episode, closed at its reset
        (True, 2, 4),
        (False, None, 1),
    ]
    out = check_plans(torch.zeros(1, 3, 6), MazeSimulator("umaze"), MAZE, episodes=record.episodes)
    assert out["success_rate"] == pytest.approx(2 / 3)
    assert out["mean_time_to_goal"] == pytest.approx(1.5)
    out = check_plans(
        torch.zeros(1, 3, 6), MazeSimulator("umaze"), MAZE, episodes=[record.episodes[-1]]
    )
    assert math.isnan(out["mean_time_to_goal"]) and out["success_rate"] == 0.0
    with pytest.raises(ValueError, match="no plan"):
        _ = PlanRecorder(planner).plans


def test_plot_plan_check(tmp_path):
    checks = {
        "diffuser": {"sim_e_normalized": 2.0, "vae_e_forward": 1.0, "wall_crossing_share": 0.2},
        "dadp-f": {"sim_e_normalized": 1.0, "vae_e_forward": 0.5, "wall_crossing_share": 0.1},
    }
    path = plot_plan_check(checks, tmp_path / "plan_check.png", title="U-Maze")
    assert path.exists() and path.stat().st_size > 1000


def test_evaluate_batched_scores_each_envs_first_episode():
    """The batched evaluation equals running each env alone with its seed of the chain, masking the
    steps after the first done (Hopper under a constant action falls at different times)."""
    import functools

    from torchrl_dadp.envs import EvalTask, evaluate_batched

    class Constant(torch.nn.Module):
        def forward(self, td):
            td["action"] = torch.full((*td.batch_size, 3), 0.3)
            return td

    policy = Constant()
    task = EvalTask("locomotion", "Hopper-v5")
    make_env = functools.partial(task.make_env, None)
    for max_steps in (80, 1000):
        summary, rollout = evaluate_batched(
            make_env,
            policy,
            num_episodes=3,
            max_steps=max_steps,
            score_name=task.score_name,
            seed=5,
        )
        mask = rollout["collector", "mask"]
        returns, lengths, seed = [], [], 5
        for _ in range(3):
            env = make_env()
            next_seed = env.set_seed(seed)
            alone = env.rollout(max_steps, policy=policy)  # stops at the first done
            env.close()
            returns.append(float(alone["next", "reward"].sum()))
            lengths.append(alone.shape[0])
            seed = next_seed
        assert mask.sum(-1).tolist() == lengths
        assert summary["return_mean"] == pytest.approx(float(np.mean(returns)), rel=1e-5)
        assert min(lengths) < 80  # an episode ended inside the window, so the mask mattered
        # the rollout ends with the last episode, not at max_steps
        assert rollout.shape[-1] == (max(lengths) if max(lengths) < max_steps else max_steps)
    assert max(lengths) < 1000
    again, _ = evaluate_batched(
        make_env, policy, num_episodes=3, max_steps=80, score_name=task.score_name, seed=5
    )
    assert again["return_mean"] == summary["return_mean"]
    with pytest.raises(ValueError, match="num_episodes"):
        evaluate_batched(make_env, policy, num_episodes=0, max_steps=5, score_name=task.score_name)


def test_paired_difference_and_episode_scores():
    from torchrl_dadp.envs import paired_difference, score_summary

    s = score_summary([161.86, 23.85, 92.855], "maze2d-umaze-v1")
    assert s["scores"] == pytest.approx([100.0, 0.0, 50.0])
    m, se = paired_difference([10.0, 20.0, 30.0, 40.0], [9.0, 18.0, 27.0, 36.0])
    assert m == pytest.approx(2.5) and se == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2)
    with pytest.raises(ValueError, match="equal-length"):
        paired_difference([1.0, 2.0], [1.0])


def test_maze_plan_plot_draws_at_most_max_plans(tmp_path, monkeypatch):
    """A planner replanning every step makes hundreds of plans: the figure shows a few, spread out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.axes
    from tensordict import TensorDict

    from torchrl_dadp.envs import MAZES, plot_maze_plans
    from torchrl_dadp.modules import TransitionLayout

    layout = TransitionLayout(4, 2)
    n = 40
    rollout = TensorDict(
        {
            "observation": torch.zeros(n, 4),
            ("planner", "step"): torch.zeros(n, 1, dtype=torch.long),  # a new plan every step
            ("planner", "trajectory"): torch.randn(n, 8, 6) * 0.3,
        },
        [n],
    )
    calls = []
    plot = matplotlib.axes.Axes.plot
    monkeypatch.setattr(
        matplotlib.axes.Axes,
        "plot",
        lambda self, *a, **k: calls.append(k.get("label")) or plot(self, *a, **k),
    )
    plot_maze_plans(rollout, MAZES["umaze"], layout, tmp_path / "p.png", max_plans=5)
    assert len(calls) == 1 + 5  # the executed path and five plans
    assert "planned (5 of 40)" in calls and (tmp_path / "p.png").exists()


def test_evaluate_planner_is_seeded_and_checks_the_plans_it_made():
    """The one evaluation of the app, the pretrained CLI and the alignment benchmark: the same
    seed gives the same episodes and sampling noise (common random numbers), and the first
    ``check`` plans it made are the ones replayed in the simulator."""
    from torchrl_dadp import load_planner
    from torchrl_dadp.envs import EvalTask, evaluate_planner

    task = EvalTask("maze2d", "umaze", max_episode_steps=40)
    planner = load_planner(
        "pretrained:maze2d-umaze", "diffuser", action_spec=task.make_env(None).action_spec
    )
    simulator = make_simulator("maze2d", "umaze")
    runs = [
        evaluate_planner(planner, task, episodes=3, seed=5, check=4, simulator=simulator)
        for _ in range(2)
    ]
    (first, episode, record), (again, _, _) = runs
    assert first["scores"] == again["scores"] and len(first["scores"]) == 3
    assert first["plan_check"] == again["plan_check"] and first["plan_check"]["plans"] == 4
    # replan every 32 steps: 2 plans in each 40-step episode, the first 4 checked
    assert record.plans.shape[0] == 6
    alone = check_plans(
        record.plans[:4],
        simulator,
        planner.layout,
        normalization=planner.normalization,
        episodes=record.episodes,
    )
    assert alone == first["plan_check"]
    assert episode.shape[0] == 40 and first["seconds_per_step"] > 0
    simulator.close()
