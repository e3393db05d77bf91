"""benchmarks/inverse_swap.py: the reach error under the true dynamics, its tables, its refusals."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import module_from_file

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def swap():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # it imports scaling.py and alignment_options.py
    try:
        yield module_from_file("benchmarks/inverse_swap.py")
    finally:
        sys.path.pop(0)


def test_reach_error_is_zero_for_the_action_that_made_the_step_and_reads_positions(swap):
    from torchrl_dadp.envs import make_simulator

    sim = make_simulator("maze2d", "umaze")
    try:
        rng = np.random.default_rng(0)
        states = np.array([[1.0, 1.0, 0.1, -0.2], [2.0, 1.2, -0.5, 0.3], [3.0, 3.0, 0.0, 0.0]])
        actions = rng.uniform(-1, 1, (3, 2))
        reached = np.stack([sim.step(s, a) for s, a in zip(states, actions)])
        assert swap.reach_error(sim, states, actions, reached) == pytest.approx(np.zeros(3))
        off = reached.copy()
        off[:, 2:] += 7.0  # velocities are not part of the error
        off[0, :2] += [0.03, -0.04]  # a position 0.05 away
        assert swap.reach_error(sim, states, actions, off) == pytest.approx([0.05, 0.0, 0.0])
    finally:
        sim.close()


def _row(mean, se, success, contact=0.0, first=0.03, gap=0.05, backward=0.1):
    return {"score_mean": mean, "score_se": se, "success_share": success, "wall_contact": contact,
            "first_step": first, "target_gap": gap, "target_backward": backward}  # fmt: skip


def test_the_tables_put_every_pair_in_its_cell(swap):
    record = {
        "runs": ["runs/s0", "runs/s1"],
        "updates": 32000,
        "row": "diffuser/inverse-place",
        "seed": 100,
        "episodes": 20,
        "data_step": 0.0312,
        "data": {
            "0": {"action_error": 0.1, "reach_error": 0.002, "data_reach_error": 0.0},
            "1": {"action_error": 0.5, "reach_error": 0.009, "data_reach_error": 0.0},
        },
        "plans": {
            "0": {"plan_step": 0.04, "own_action": 0.03, "inverse_0": 0.01, "inverse_1": 0.02}
        },
        "swap": {
            "0-0": _row(95.0, 6.9, 1.0),
            "0-1": _row(12.2, 3.0, 0.15, 0.625, 0.431, 0.5, 0.58),
            "1-0": _row(40.0, 9.0, 0.5),
        },
    }
    text = swap.table(record)
    assert "run 0 = `runs/s0`, run 1 = `runs/s1`; snapshot 32,000" in text
    assert "| run 1 | 0.5000 | 0.00900 | 0.00000 |" in text
    assert "| run 0 | 0.0400 | 0.0300 | 0.0100 | 0.0200 |" in text
    assert "| run 0 | 95.0 ± 6.9 (100 %) | 12.2 ± 3.0 (15 %) |" in text
    assert "| run 1 | 40.0 ± 9.0 (50 %) | – |" in text  # not measured yet
    assert "| run 0 | 0 % / 0.030 / 0.050 / 10 % | 62 % / 0.431 / 0.500 / 58 % |" in text


def _run_folder(path: Path, horizon: int) -> Path:
    (path / ".hydra").mkdir(parents=True)
    (path / ".hydra" / "config.yaml").write_text(
        f"data:\n  horizon: {horizon}\n  seed: 0\n  steps: 200000\nenv:\n  name: umaze\n"
    )
    return path


def test_runs_of_one_recipe_are_required(swap, tmp_path):
    a = _run_folder(tmp_path / "H128" / "seed0", 128)
    b = _run_folder(tmp_path / "H64" / "seed1", 64)
    with pytest.raises(SystemExit, match="two or more run folders"):
        swap.check_runs([a])
    with pytest.raises(
        SystemExit, match=r"differ in data.horizon: .*H128/seed0.*128.*H64/seed1.*64"
    ):
        swap.check_runs([a, b])
    with pytest.raises(SystemExit, match="unknown row 'nope'"):
        swap.main([str(a), str(_run_folder(tmp_path / "H128" / "seed1", 128)),
                   "--updates", "8000", "--out", str(tmp_path / "x.json"), "--row", "nope"])  # fmt: skip


def test_episode_ends_reads_success_wall_contact_first_steps_and_target_gaps(swap):
    import torch
    from tensordict import TensorDict

    from torchrl_dadp.mazes import maze_spec
    from torchrl_dadp.modules import TransitionLayout

    T, H = 40, 8
    pos = torch.zeros(2, T, 2)
    # episode 0 (20 steps) walks left along U-Maze's top corridor (y = 1) 0.05 a step towards the
    # goal (-1.3, 1), never within 0.15 of a wall; its plans continue from it 0.03 a step ahead
    pos[0, :, 0] = (-0.05 * torch.arange(T)).clamp(min=-1.0)
    pos[0, :, 1] = 1.0
    # episode 1 (40 steps) sits pressed against the top wall (its face at y = 1.5), and every plan
    # it makes jumps back to the corner (1.1, 1.2) from its first planned step on
    pos[1] = torch.tensor([0.6, 1.3966])
    obs = torch.cat([pos, torch.zeros(2, T, 2)], -1)
    step = (torch.arange(T) % 4).expand(2, T).reshape(2, T, 1)  # a new plan every 4 steps
    planned = torch.zeros(2, T, H, 4)
    planned[0, :, :, :2] = pos[0, :, None] + torch.arange(H)[:, None] * torch.tensor([-0.03, 0.0])
    planned[1, :, 0, :2] = pos[1]
    planned[1, :, 1:, :2] = torch.tensor([1.1, 1.2])
    layout = TransitionLayout(4, 2)  # Diffuser's packing, actions first
    plans = layout.pack(planned, torch.full((2, T, H, 2), 5.0))  # actions are not read
    success = torch.zeros(2, T, 1, dtype=torch.bool)
    success[0, 18:] = True
    mask = torch.ones(2, T, dtype=torch.bool)
    mask[0, 20:] = False  # episode 0 ended after 20 steps
    rollout = TensorDict(
        {
            ("collector", "mask"): mask,
            "observation": obs,
            ("next", "observation"): obs,
            ("next", "success"): success,
            "desired_goal": torch.tensor([-1.3, 1.0]).expand(2, T, 2),
            ("planner", "trajectory"): plans,
            ("planner", "step"): step,
        },
        batch_size=[2, T],
    )
    ends = swap.episode_ends(rollout, maze_spec("umaze"), layout)
    jump = (0.5**2 + 0.1966**2) ** 0.5
    assert ends["success"] == [True, False] and ends["success_share"] == 0.5
    assert ends["final_distance"] == pytest.approx([0.35, (1.9**2 + 0.3966**2) ** 0.5])
    assert ends["end"] == [[-0.95, 1.0], [0.6, 1.3966]]
    assert ends["wall_contact"] == pytest.approx(40 / 60)
    assert ends["plans_made"] == 5 + 10
    assert ends["first_step"] == pytest.approx((5 * 0.03 + 10 * jump) / 15)
    # episode 0's target is k + 1 steps ahead at plan step k = 0 … 3: 0.075 on average
    assert ends["target_gap"] == pytest.approx((20 * 0.075 + 40 * jump) / 60)
    assert ends["target_backward"] == pytest.approx(40 / 60)  # episode 1's targets, every step


def test_maze_distance_goes_around_the_walls(swap):
    from torchrl_dadp.mazes import maze_spec

    to_goal = swap.maze_distance(maze_spec("umaze"), np.array([-1.0, 1.0]))
    top, bottom, wall = to_goal(np.array([[1.0, 1.0], [-1.0, -1.0], [0.0, 0.0]]))
    assert top == pytest.approx(2.0, abs=0.06)  # straight along the top corridor
    # around the inner wall's corners (0.5, ±0.5): 2 · √(1.5² + 0.5²) + 1 = 4.16, the grid ≤ 8 % more
    assert 4.16 - 0.06 <= bottom <= 4.16 * 1.08 + 0.06
    assert wall == np.inf
