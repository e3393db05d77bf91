"""Dataset generators: Maze2D recipe sanity, re-simulation, relabelling, locomotion protocol, CLI."""

from __future__ import annotations

import glob
import json
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch

from torchrl_dadp.data import load_offline_dataset, normalized_score, read_d4rl_hdf5
from torchrl_dadp.data.generate import main as generate_main
from torchrl_dadp.data.generation.locomotion import (
    load_actor_checkpoint,
    make_sac_actor,
    rollout_episodes,
    save_actor_checkpoint,
    select_checkpoints,
)
from torchrl_dadp.data.generation.maze2d import (
    QIterationPlanner,
    WaypointController,
    generate_maze2d,
)
from torchrl_dadp.envs import MAZES, make_maze2d_env, make_maze2d_gym
from torchrl_dadp.envs.maze2d import make_point_maze


@pytest.fixture
def umaze(umaze_20k):  # the session's shared 20k-step U-Maze dataset (conftest)
    return umaze_20k


class TestMaze2D:
    def test_positions_never_in_walls_and_actions_in_bounds(self, umaze):
        arrays, _ = umaze
        assert not MAZES["umaze"].in_wall(arrays["observations"][:, :2]).any()
        assert not MAZES["umaze"].in_wall(arrays["next_observations"][:, :2]).any()
        assert arrays["actions"].min() >= -1.0 and arrays["actions"].max() <= 1.0
        # noise std 0.5 clipped: actions often saturate, and are not all saturated
        saturated = (np.abs(arrays["actions"]) == 1.0).mean()
        assert 0.05 < saturated < 0.95

    @pytest.mark.parametrize("maze", ["medium", "large"])
    def test_larger_mazes_stay_out_of_walls(self, maze):
        arrays, _ = generate_maze2d(maze, steps=5_000, seed=1, progress=False)
        assert not MAZES[maze].in_wall(arrays["observations"][:, :2]).any()

    def test_goal_switch_rate_matches_d4rl(self, umaze):
        arrays, _ = umaze
        # D4RL maze2d-umaze-v1: 12,459 switches in 1M steps, one per ~80 steps
        steps_per_switch = len(arrays["timeouts"]) / arrays["timeouts"].sum()
        assert 65 < steps_per_switch < 100
        assert not arrays["terminals"].any()

    def test_resimulation_reproduces_next_observation(self, umaze):
        arrays, _ = umaze
        env = make_point_maze(MAZES["umaze"])
        env.reset(seed=0)
        point = env.unwrapped.point_env
        rng = np.random.default_rng(0)
        for t in rng.choice(len(arrays["actions"]), size=200, replace=False):
            point.set_state(
                arrays["infos/qpos"][t].astype(np.float64),
                arrays["infos/qvel"][t].astype(np.float64),
            )
            obs, *_ = point.step(arrays["actions"][t])
            np.testing.assert_allclose(obs, arrays["next_observations"][t], atol=1e-5)
        env.close()
        # the stream is continuous: next observation t is observation t + 1
        np.testing.assert_array_equal(arrays["next_observations"][:-1], arrays["observations"][1:])

    def test_rewards_follow_relabel_rule(self, umaze):
        arrays, meta = umaze
        goal = MAZES["umaze"].eval_goal
        d = np.linalg.norm(arrays["next_observations"][:, :2] - goal, axis=-1)
        np.testing.assert_array_equal(arrays["rewards"], (d <= 0.5).astype(np.float32))
        assert arrays["rewards"].sum() > 100  # the goal is visited
        assert (meta["eval_goal_x"], meta["eval_goal_y"]) == pytest.approx(tuple(goal))
        dense, _ = generate_maze2d("umaze", steps=500, seed=0, reward_type="dense", progress=False)
        d = np.linalg.norm(dense["next_observations"][:, :2] - goal, axis=-1)
        np.testing.assert_allclose(dense["rewards"], np.exp(-d), rtol=1e-6)

    def test_same_seed_same_data(self):
        a, _ = generate_maze2d("umaze", steps=3000, seed=5, progress=False)
        b, _ = generate_maze2d("umaze", steps=3000, seed=5, progress=False)
        c, _ = generate_maze2d("umaze", steps=3000, seed=6, progress=False)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
        assert not np.array_equal(a["actions"], c["actions"])

    def test_planner_shortest_paths(self):
        planner = QIterationPlanner(MAZES["umaze"])
        # U-Maze: from the bottom-left (3, 1) to the goal (1, 1) goes round the U
        assert planner.path((3, 1), (1, 1)) == [(3, 2), (3, 3), (2, 3), (1, 3), (1, 2), (1, 1)]
        assert planner.path((1, 1), (1, 1)) == []

    def test_noise_free_controller_reaches_goal(self):
        env = make_maze2d_gym("umaze")
        obs, _ = env.reset(seed=0, options={"start": MAZES["umaze"].nominal_point((3, 1))})
        controller = WaypointController(MAZES["umaze"], np.random.default_rng(0))
        rewards = []
        for _ in range(300):
            state = obs["observation"]
            action, _ = controller(state[:2], state[2:], obs["desired_goal"])
            obs, reward, *_ = env.step(action)
            rewards.append(reward)
        env.close()
        # from the far end of the U it arrives within 200 steps and then stays at the goal
        first = rewards.index(1.0)
        assert first < 200 and all(r == 1.0 for r in rewards[first:])


class TestEvalEnvs:
    def test_single_task_goal_horizon_success(self, tmp_path, monkeypatch):
        import tempfile

        # gymnasium-robotics writes <temp dir>/ant_maze.xml, a name shared by every process on the
        # machine: point this process's temp dir elsewhere, so another run cannot race the check
        monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
        env = make_maze2d_env("umaze", seed=0)
        assert not glob.glob(str(tmp_path / "ant_maze*.xml"))  # no XML left behind
        monkeypatch.undo()
        td = env.rollout(1000, break_when_any_done=True)
        assert td.shape[0] == 300  # D4RL umaze horizon
        goal = torch.as_tensor(MAZES["umaze"].eval_goal, dtype=torch.float32)
        assert torch.allclose(td["desired_goal"], goal.expand(300, 2))
        d = (td["next", "observation"][:, :2] - goal).norm(dim=-1)
        assert torch.equal(td["next", "success"].squeeze(-1), d <= 0.5)
        assert torch.equal(td["next", "reward"].squeeze(-1), (d <= 0.5).float())
        assert not td["next", "terminated"].any()
        assert env.reset()["desired_goal"].shape == (2,)
        env.close()

    def test_multi2d_goal_changes_per_episode(self):
        env = make_maze2d_env("umaze", multi_goal=True, seed=0)
        goals = torch.stack([env.reset()["desired_goal"] for _ in range(6)])
        assert len({tuple(g.tolist()) for g in goals}) == 6
        assert not MAZES["umaze"].in_wall(goals.numpy()).any()
        env.close()

    @staticmethod
    def _shipped_references():
        import json

        from torchrl_dadp.data.generate import ASSETS

        return json.loads((ASSETS / "maze2d_reference_scores.json").read_text())

    def test_shipped_reference_scores_are_what_the_recipe_measures(self):
        """The shipped U-Maze references are recomputed (100 random and 100 controller episodes,
        seed 0) to the last digit, and ``normalized_score`` is ``100 (R − min) / (max − min)`` on them."""
        from torchrl_dadp.envs.reference_scores import compute_reference_scores

        shipped = self._shipped_references()
        assert shipped["maze2d-umaze-pointmaze"] == compute_reference_scores(
            "umaze", episodes=100, seed=0
        )
        for name, ref in shipped.items():
            lo, hi = ref["ref_min"], ref["ref_max"]
            assert normalized_score(name, lo) == pytest.approx(0.0, abs=1e-9)
            assert normalized_score(name, hi) == pytest.approx(100.0)
            assert normalized_score(name, 0.25 * lo + 0.75 * hi) == pytest.approx(75.0)

    @pytest.mark.slow
    @pytest.mark.parametrize(
        "maze,multi_goal",
        [("umaze", True), ("medium", False), ("medium", True), ("large", False), ("large", True)],
    )
    def test_shipped_reference_scores_recomputed(self, maze, multi_goal):
        from torchrl_dadp.envs.reference_scores import compute_reference_scores, reference_name

        got = compute_reference_scores(maze, multi_goal=multi_goal, episodes=100, seed=0)
        assert self._shipped_references()[reference_name(maze, multi_goal)] == got

    def test_unknown_maze(self):
        with pytest.raises(ValueError, match="unknown maze 'tiny'"):
            make_maze2d_env("tiny")


class TestLocomotion:
    def test_episodes_end_at_timeout_or_termination(self):
        arrays = rollout_episodes(
            "Hopper-v5", None, steps=600, seed=0, num_envs=2, max_episode_steps=40, progress=False
        )
        assert len(arrays["actions"]) == 600
        ends = np.flatnonzero(arrays["terminals"] | arrays["timeouts"])
        assert ends[-1] == 599
        lengths = np.diff(np.r_[-1, ends])
        # full-length episodes end with a timeout, shorter ones with a termination (the last may be cut)
        for end, length in zip(ends[:-1], lengths[:-1]):
            assert length <= 40
            assert arrays["timeouts"][end] == (length == 40 and not arrays["terminals"][end])
            assert arrays["terminals"][end] or length == 40
        assert not (arrays["terminals"] & arrays["timeouts"]).any()

    @pytest.mark.parametrize("policy", ["random", "actor"])
    def test_transitions_chain_and_resimulate(self, policy):
        # every row is one real transition: s_{t+1} is the next row's s_t within an episode, the
        # observation is the stored MuJoCo state's, and stepping that state with a_t gives s_{t+1}
        torch.manual_seed(0)
        actor = make_sac_actor(11, 3) if policy == "actor" else None
        arrays = rollout_episodes("Hopper-v5", actor, steps=400, seed=5, num_envs=3, progress=False)
        obs, nxt, act = arrays["observations"], arrays["next_observations"], arrays["actions"]
        ends = np.flatnonzero(arrays["terminals"] | arrays["timeouts"])
        inside = np.setdiff1d(np.arange(len(obs) - 1), ends)
        np.testing.assert_array_equal(nxt[inside], obs[inside + 1])
        assert len(np.unique(obs, axis=0)) == len(obs)
        qpos, qvel = (
            arrays["infos/qpos"].astype(np.float64),
            arrays["infos/qvel"].astype(np.float64),
        )
        np.testing.assert_allclose(obs, np.c_[qpos[:, 1:], qvel.clip(-10, 10)], atol=1e-6)
        sim = gymnasium.make("Hopper-v5").unwrapped
        sim.reset(seed=0)
        for t in range(0, len(obs), 7):
            sim.set_state(qpos[t], qvel[t])
            np.testing.assert_allclose(sim.step(act[t])[0], nxt[t], atol=1e-4, rtol=1e-4)
        sim.close()

    def test_actor_rollouts_deterministic_and_in_bounds(self, tmp_path):
        torch.manual_seed(0)
        actor = make_sac_actor(11, 3)
        path = save_actor_checkpoint(
            tmp_path / "a.pt",
            actor,
            env_name="Hopper-v5",
            frames=1,
            eval_return=0.0,
            observation_dim=11,
            action_dim=3,
            hidden_sizes=[256, 256],
        )
        loaded, meta = load_actor_checkpoint(path)
        assert meta["frames"] == 1
        a = rollout_episodes("Hopper-v5", loaded, steps=300, seed=3, num_envs=3, progress=False)
        b = rollout_episodes("Hopper-v5", actor, steps=300, seed=3, num_envs=3, progress=False)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
        assert np.abs(a["actions"]).max() <= 1.0
        np.testing.assert_array_equal(a["infos/qpos"].shape, (300, 6))

    def test_select_checkpoints(self):
        index = [
            {"frames": f, "eval_return": r}
            for f, r in [(10, 300.0), (20, 1000.0), (30, 1200.0), (40, 2500.0)]
        ]
        chosen = select_checkpoints(index, "Hopper-v5")
        # D4RL's hopper-medium level, 44.3 normalized: -20.27 + 0.443 (3234.3 + 20.27) = 1421.5
        assert chosen["target_return"] == pytest.approx(-20.272305 + 0.443 * (3234.3 + 20.272305))
        assert chosen["medium"]["frames"] == 30
        assert chosen["expert"]["frames"] == 40
        # a ≥ 50-episode evaluation overrides the run's 5-episode one, for both choices
        index[1]["selection_return"] = 1400.0
        index[2]["selection_return"] = 900.0
        chosen = select_checkpoints(index, "Hopper-v5")  # only the evaluated two are candidates
        assert (chosen["medium"]["frames"], chosen["expert"]["frames"]) == (20, 20)

    def test_episode_returns_equal_one_env_stepped_by_hand(self):
        """The batched evaluation is the sequential one: with one env, episode k reset with seed
        + k and every action ``tanh(loc + scale·ε)`` from one generator give the same returns."""
        from torchrl_dadp.data.generation.locomotion import _sample_actions, episode_returns

        torch.manual_seed(0)
        actor = make_sac_actor(11, 3, hidden_sizes=(16, 16))
        got = episode_returns("Hopper-v5", actor, episodes=4, seed=7, num_envs=1)
        env = gymnasium.make("Hopper-v5")
        generator = torch.Generator().manual_seed(7)
        want = []
        for k in range(4):
            obs, _ = env.reset(seed=7 + k)
            total, done = 0.0, False
            while not done:
                with torch.no_grad():
                    action = _sample_actions(actor[0].module, obs[None], generator)[0]
                obs, reward, terminated, truncated, _ = env.step(action)
                total += reward
                done = terminated or truncated
            want.append(total)
        env.close()
        np.testing.assert_allclose(got, want, rtol=1e-12)
        batched = episode_returns("Hopper-v5", actor, episodes=5, seed=7, num_envs=3)
        assert len(batched) == 5
        np.testing.assert_array_equal(
            batched, episode_returns("Hopper-v5", actor, episodes=5, seed=7, num_envs=3)
        )

    def test_evaluate_checkpoints_records_the_selection_means(self, tmp_path):
        from torchrl_dadp.data.generation import episode_returns, evaluate_checkpoints
        from torchrl_dadp.data.generation.locomotion import write_index

        index = []
        for k, frames in enumerate((1000, 2000)):
            torch.manual_seed(k)
            path = f"checkpoints/actor_{frames:07d}.pt"
            (tmp_path / "checkpoints").mkdir(exist_ok=True)
            save_actor_checkpoint(
                tmp_path / path,
                make_sac_actor(11, 3, hidden_sizes=(16, 16)),
                env_name="Hopper-v5",
                frames=frames,
                eval_return=0.0,
                observation_dim=11,
                action_dim=3,
                hidden_sizes=[16, 16],
            )
            index.append({"frames": frames, "eval_return": 0.0, "path": path})
        write_index(tmp_path / "index.json", index)
        out = evaluate_checkpoints(tmp_path, "Hopper-v5", episodes=3, seed=5, progress=False)
        stored = json.loads((tmp_path / "index.json").read_text())
        assert stored == out
        for entry in stored:
            actor, _ = load_actor_checkpoint(tmp_path / entry["path"])
            returns = episode_returns("Hopper-v5", actor, episodes=3, seed=5)
            assert entry["selection_return"] == pytest.approx(returns.mean())
            assert entry["selection_se"] == pytest.approx(returns.std(ddof=1) / np.sqrt(3))
            assert (entry["selection_episodes"], entry["selection_seed"]) == (3, 5)
        with pytest.raises(FileNotFoundError, match="index.json not found"):
            evaluate_checkpoints(tmp_path / "nowhere", "Hopper-v5")
        with pytest.raises(ValueError, match=r"no checkpoints at frames \[3000\]"):
            evaluate_checkpoints(tmp_path, "Hopper-v5", frames=[1000, 3000])

    def test_bad_checkpoint(self, tmp_path):
        bad = tmp_path / "bad.pt"
        torch.save({"weights": 1}, bad)
        with pytest.raises(ValueError, match="not a torchrl_dadp SAC actor checkpoint"):
            load_actor_checkpoint(bad)
        with pytest.raises(FileNotFoundError):
            load_actor_checkpoint(tmp_path / "missing.pt")


class TestCLI:
    def test_maze2d_d4rl_and_minari(self, tmp_path, capsys):
        out = tmp_path / "umaze.hdf5"
        assert (
            generate_main(
                ["maze2d", "--maze", "umaze", "--steps", "2000", "--seed", "0", "--out", str(out)]
            )
            == 0
        )
        rb = load_offline_dataset(out)
        assert rb.metadata["steps"] == 2000
        again = generate_main(["maze2d", "--steps", "2000", "--out", str(out)])
        assert again == 2 and "exists; pass --overwrite" in capsys.readouterr().err
        assert generate_main(["maze2d", "--steps", "2000", "--out", str(out), "--overwrite"]) == 0
        root = tmp_path / "minari"
        assert (
            generate_main(["maze2d", "--steps", "2000", "--format", "minari", "--out", str(root)])
            == 0
        )
        from_minari = load_offline_dataset("minari:maze2d/umaze-sparse-v0", root=root).transitions
        from_d4rl = rb.transitions
        for key in (
            "observation",
            "action",
            ("next", "observation"),
            ("next", "reward"),
            "episode",
        ):
            assert torch.equal(from_minari[key], from_d4rl[key]), key

    def test_same_seed_identical_file(self, tmp_path):
        paths = [tmp_path / f"{i}.hdf5" for i in range(2)]
        for p in paths:
            assert generate_main(["maze2d", "--steps", "1500", "--seed", "4", "--out", str(p)]) == 0
        assert paths[0].read_bytes() == paths[1].read_bytes()

    def test_locomotion_random(self, tmp_path):
        out = tmp_path / "hopper-random.hdf5"
        code = generate_main(
            [
                "locomotion",
                "--env",
                "Hopper-v5",
                "--level",
                "random",
                "--steps",
                "800",
                "--out",
                str(out),
            ]
        )
        assert code == 0
        arrays = read_d4rl_hdf5(out)
        assert len(arrays["actions"]) == 800

    def test_cached_locomotion_file_of_an_old_generator_is_generated_again(self, tmp_path):
        import h5py

        from torchrl_dadp.data.generate import cached_dataset
        from torchrl_dadp.data.generation.locomotion import GENERATOR_VERSION

        def make():
            return cached_dataset(
                "locomotion", "Hopper-v5", cache=tmp_path, steps=300, level="random"
            )

        path = make()
        with h5py.File(path, "r") as f:
            assert f["metadata/generator_version"][()] == GENERATOR_VERSION == 2
            good = f["observations"][:]
        stamp = path.stat().st_mtime_ns
        assert make() == path and path.stat().st_mtime_ns == stamp  # current version: reused
        with h5py.File(path, "r+") as f:  # a version-1 file: no entry, aliased observations
            del f["metadata/generator_version"]
            f["observations"][:] = good[-1]
        with pytest.warns(UserWarning, match="generator version 1, whose observations are wrong"):
            assert make() == path
        with h5py.File(path, "r") as f:
            assert f["metadata/generator_version"][()] == GENERATOR_VERSION
            np.testing.assert_array_equal(f["observations"][:], good)  # same seed, same data

    def test_cached_locomotion_file_of_other_actors_is_generated_again(self, tmp_path, monkeypatch):
        """A cached medium / medium-expert file records the SHA-256 of the actors it was rolled out
        with: reused while the shipped actors are the same, generated again (with a warning) when
        they were replaced or the file does not say."""
        import shutil

        import h5py

        import torchrl_dadp.data.generate as generate_module
        from torchrl_dadp.data.generate import cached_dataset, sac_assets_dir

        shipped = tmp_path / "assets"
        shutil.copytree(sac_assets_dir("Hopper-v5"), shipped)
        monkeypatch.setattr(generate_module, "sac_assets_dir", lambda env: shipped)

        def make(level="medium"):
            return cached_dataset(
                "locomotion", "Hopper-v5", cache=tmp_path / "cache", steps=300, level=level
            )

        path = make()
        with h5py.File(path, "r") as f:
            recorded = f["metadata/actors_sha256"][()].decode()
        stamp = path.stat().st_mtime_ns
        assert make() == path and path.stat().st_mtime_ns == stamp  # the same actors: reused
        expert = make("medium-expert")
        with h5py.File(expert, "r") as f:
            assert f["metadata/actors_sha256"][()].decode() != recorded  # medium and expert
        shutil.copy(shipped / "expert.pt", shipped / "medium.pt")  # new medium actors ship
        with pytest.warns(
            UserWarning,
            match=f"not rolled out with the shipped Hopper-v5 SAC actors \\(actors SHA-256 {recorded[:12]}",
        ):
            assert make() == path
        with h5py.File(path, "r+") as f:
            assert f["metadata/actors_sha256"][()].decode() != recorded
            del f["metadata/actors_sha256"]  # a file from before the record
        with pytest.warns(UserWarning, match="actors SHA-256 not recorded"):
            make()
        with pytest.warns(UserWarning, match="not rolled out with"):
            make("medium-expert")  # its medium half changed too

    @pytest.mark.parametrize(
        "argv,message",
        [
            (["locomotion", "--env", "Nope-v0", "--level", "random"], "unknown env 'Nope-v0'"),
            (["locomotion", "--level", "expertish"], "unknown level 'expertish'"),
            (["locomotion", "--level", "medium-replay"], "medium-replay needs"),
            (["maze2d", "--steps", "0"], "--steps must be positive"),
        ],
    )
    def test_errors_are_one_line(self, tmp_path, capsys, argv, message):
        assert generate_main(argv + ["--out", str(tmp_path / "x.hdf5")]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
        assert not (tmp_path / "x.hdf5").exists()

    def test_output_under_a_file(self, tmp_path, capsys):
        blocker = tmp_path / "file"
        blocker.write_text("x")
        assert generate_main(["maze2d", "--steps", "100", "--out", str(blocker / "a.hdf5")]) == 2
        assert "is a file, not a folder" in capsys.readouterr().err

    def test_unwritable_output(self, tmp_path, capsys):
        import os

        locked = tmp_path / "locked"
        locked.mkdir()
        os.chmod(locked, 0o500)
        try:
            if os.access(locked, os.W_OK):
                pytest.skip("running as a user that can write anywhere")
            assert generate_main(["maze2d", "--steps", "100", "--out", str(locked / "a.hdf5")]) == 2
            assert "not writable" in capsys.readouterr().err
        finally:
            os.chmod(locked, 0o700)


_SELECTIONS = {
    p.parent.name: json.loads(p.read_text())
    for p in (Path(__file__).resolve().parents[1] / "torchrl_dadp" / "assets" / "sac").glob(
        "*/selection.json"
    )
}
SHIPPED_ACTOR_ENVS = sorted(
    e for e, s in _SELECTIONS.items() if "selection_episodes" in s["medium"]
)


class TestShippedActors:
    def test_every_env_ships_a_fifty_episode_selection(self):
        """Every shipped actor pair was chosen on ≥ 50-episode evaluations (Hopper's session-3 actors,
        chosen on 5, were replaced in session 11), with a medium-replay digest to re-run it against."""
        assert sorted(_SELECTIONS) == ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5"]
        assert SHIPPED_ACTOR_ENVS == sorted(_SELECTIONS)
        assert all("digest" in s["medium_replay"] for s in _SELECTIONS.values())

    @pytest.mark.parametrize("env_name", SHIPPED_ACTOR_ENVS)
    def test_shipped_actors_regenerate_data_at_their_recorded_level(self, env_name, tmp_path):
        """Each shipped medium actor was chosen on a ≥ 50-episode evaluation near D4RL's medium level,
        the expert is the best evaluated checkpoint, and a few regenerated episodes return what the
        record says (within 4 of its standard errors, plus the spread of 3 episodes)."""
        from torchrl_dadp.data.generate import sac_assets_dir
        from torchrl_dadp.data.generation.locomotion import (
            SELECTION_EPISODES,
            episode_returns,
            medium_target,
        )

        assets = sac_assets_dir(env_name)
        selection = json.loads((assets / "selection.json").read_text())
        medium, expert = selection["medium"], selection["expert"]
        assert medium["selection_episodes"] >= SELECTION_EPISODES
        assert selection["target_return"] == pytest.approx(medium_target(env_name))
        evaluated = [e for e in selection["history"] if "selection_return" in e]
        assert (
            min(evaluated, key=lambda e: abs(e["selection_return"] - selection["target_return"]))[
                "frames"
            ]
            == medium["frames"]
        )
        assert expert["selection_return"] == max(e["selection_return"] for e in evaluated)
        assert selection["medium_replay"]["frames"] == medium["frames"]
        actor, _ = load_actor_checkpoint(assets / "medium.pt")
        got = episode_returns(env_name, actor, episodes=3, seed=medium["selection_seed"])
        recorded_sd = medium["selection_se"] * np.sqrt(medium["selection_episodes"])
        assert (
            abs(got.mean() - medium["selection_return"])
            < 4 * medium["selection_se"] + 2 * recorded_sd
        )
        out = tmp_path / "medium.hdf5"
        argv = [
            "locomotion",
            "--env",
            env_name,
            "--level",
            "medium",
            "--steps",
            "2000",
            "--out",
            str(out),
        ]
        assert generate_main(argv) == 0
        assert read_d4rl_hdf5(out)["actions"].shape[0] == 2000
