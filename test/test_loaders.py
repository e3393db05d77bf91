"""load_offline_dataset: D4RL HDF5, Minari, TorchRL buffers and TensorDicts give the same TED buffers."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import d4rl_arrays
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer

from torchrl_dadp.data import load_offline_dataset, write_d4rl_hdf5

TED_KEYS = [
    "observation",
    "action",
    "episode",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "terminated"),
    ("next", "truncated"),
    ("next", "done"),
]


def _assert_same(a: TensorDict, b: TensorDict, keys=TED_KEYS):
    for key in keys:
        assert torch.equal(a[key], b[key]), key


def _expected_from_episodes(episodes, flat_key=None):
    def obs(ep):
        o = ep["observations"]
        return torch.as_tensor(o[flat_key] if flat_key else o, dtype=torch.float32)

    return {
        "observation": torch.cat([obs(ep)[:-1] for ep in episodes]),
        "next_observation": torch.cat([obs(ep)[1:] for ep in episodes]),
        "action": torch.cat([torch.as_tensor(ep["actions"]) for ep in episodes]),
        "reward": torch.cat(
            [torch.as_tensor(ep["rewards"], dtype=torch.float32) for ep in episodes]
        ),
        "episode": torch.cat(
            [torch.full((len(ep["actions"]),), i) for i, ep in enumerate(episodes)]
        ),
        "terminated": torch.cat([torch.as_tensor(ep["terminations"]) for ep in episodes]),
    }


class TestD4RLAndMinari:
    def test_d4rl_values(self, hopper_files, hopper_episodes):
        rb = load_offline_dataset(hopper_files["d4rl"])
        data = rb.transitions
        exp = _expected_from_episodes(hopper_episodes)
        assert data.shape[0] == sum(len(ep["actions"]) for ep in hopper_episodes)
        assert torch.equal(data["observation"], exp["observation"])
        assert torch.equal(data["next", "observation"], exp["next_observation"])
        assert torch.equal(data["action"], exp["action"])
        assert torch.equal(data["next", "reward"].squeeze(-1), exp["reward"])
        assert torch.equal(data["episode"], exp["episode"])
        assert torch.equal(data["next", "terminated"].squeeze(-1), exp["terminated"])
        # every episode ends exactly once, with done = terminated | truncated
        done = data["next", "done"].squeeze(-1)
        assert int(done.sum()) == len(hopper_episodes)
        assert torch.equal(
            done, (data["next", "terminated"] | data["next", "truncated"]).squeeze(-1)
        )
        assert rb.metadata["episodes"] == len(hopper_episodes)
        assert rb.metadata["dropped_steps"] == 0
        # infos/qpos is aligned with the observation of the same step
        qpos = torch.cat([torch.as_tensor(ep["infos"]["qpos"][:-1]) for ep in hopper_episodes])
        assert torch.equal(data["info", "qpos"], qpos)

    def test_minari_equals_d4rl(self, hopper_files):
        d4rl = load_offline_dataset(hopper_files["d4rl"]).transitions
        minari = load_offline_dataset(
            f"minari:{hopper_files['minari_id']}", root=hopper_files["minari_root"]
        ).transitions
        assert d4rl.shape == minari.shape
        _assert_same(d4rl, minari, TED_KEYS + [("info", "qpos")])
        assert d4rl["observation"].abs().sum() > 0  # the all-zeros trap of MinariExperienceReplay

    def test_minari_equals_minari_load_dataset(self, hopper_files, monkeypatch):
        import minari

        monkeypatch.setenv("MINARI_DATASETS_PATH", str(hopper_files["minari_root"]))
        rb = load_offline_dataset(f"minari:{hopper_files['minari_id']}")
        reference = minari.load_dataset(hopper_files["minari_id"])
        obs = np.concatenate([ep.observations[:-1] for ep in reference.iterate_episodes()])
        rew = np.concatenate([ep.rewards for ep in reference.iterate_episodes()])
        act = np.concatenate([ep.actions for ep in reference.iterate_episodes()])
        assert torch.equal(rb.transitions["observation"], torch.as_tensor(obs, dtype=torch.float32))
        assert torch.equal(rb.transitions["action"], torch.as_tensor(act))
        assert torch.equal(
            rb.transitions["next", "reward"].squeeze(-1), torch.as_tensor(rew, dtype=torch.float32)
        )
        assert rb.metadata["episodes"] == reference.total_episodes

    def test_pointmaze_dict_observations(self, pointmaze_files, pointmaze_episodes):
        d4rl = load_offline_dataset(pointmaze_files["d4rl"]).transitions
        minari = load_offline_dataset(
            f"minari:{pointmaze_files['minari_id']}", root=pointmaze_files["minari_root"]
        ).transitions
        goal_keys = ["desired_goal", "achieved_goal", ("next", "desired_goal")]
        _assert_same(d4rl, minari, TED_KEYS + goal_keys + [("info", "success")])
        assert minari["observation"].shape[-1] == 4
        exp = _expected_from_episodes(pointmaze_episodes, flat_key="observation")
        assert torch.equal(minari["observation"], exp["observation"])
        goal = torch.cat(
            [torch.as_tensor(ep["observations"]["desired_goal"][:-1]) for ep in pointmaze_episodes]
        ).float()
        assert torch.equal(minari["desired_goal"], goal)
        # achieved_goal is the agent position
        assert torch.equal(minari["achieved_goal"], minari["observation"][:, :2])

    def test_minari_data_folder_path(self, hopper_files):
        path = hopper_files["minari_root"] / hopper_files["minari_id"] / "data"
        rb = load_offline_dataset(path)
        assert rb.metadata["steps"] == len(load_offline_dataset(hopper_files["d4rl"]))


class TestD4RLResolution:
    def test_env_var_and_upstream_file_name(self, tmp_path, monkeypatch, hopper_episodes):
        # "maze2d-umaze-v1" lives upstream as maze2d-umaze-sparse-v1.hdf5
        write_d4rl_hdf5(tmp_path / "maze2d-umaze-sparse-v1.hdf5", d4rl_arrays(hopper_episodes[:2]))
        monkeypatch.setenv("D4RL_DATASET_DIR", str(tmp_path))
        rb = load_offline_dataset("d4rl:maze2d-umaze-v1")
        assert rb.metadata["source"].endswith("maze2d-umaze-sparse-v1.hdf5")
        write_d4rl_hdf5(tmp_path / "mine-v0.hdf5", d4rl_arrays(hopper_episodes[:1]))
        assert load_offline_dataset("d4rl:mine-v0").metadata["episodes"] == 1

    def test_missing_name_lists_paths(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="hopper-medium-v2.*D4RL_DATASET_DIR"):
            load_offline_dataset("d4rl:hopper-medium-v2", root=tmp_path)


class TestWithoutNextObservations:
    def test_shift_and_drop_last_step(self, tmp_path, hopper_episodes):
        arrays = d4rl_arrays(hopper_episodes[:3])
        del arrays["next_observations"]
        path = write_d4rl_hdf5(tmp_path / "no-next.hdf5", arrays)
        rb = load_offline_dataset(path)
        data = rb.transitions
        lengths = [len(ep["actions"]) for ep in hopper_episodes[:3]]
        assert rb.metadata["dropped_steps"] == 3
        assert data.shape[0] == sum(lengths) - 3
        assert rb.episode_lengths().tolist() == [n - 1 for n in lengths]
        same = data["episode"][1:] == data["episode"][:-1]
        assert torch.equal(data["next", "observation"][:-1][same], data["observation"][1:][same])
        # the kept steps' next observations are the true ones
        exp = _expected_from_episodes(hopper_episodes[:3])
        keep = torch.cat([torch.arange(n) < n - 1 for n in lengths])
        assert torch.equal(data["next", "observation"], exp["next_observation"][keep])


class TestTorchRLSources:
    def _rollouts(self):
        from torchrl.envs import GymEnv

        env = GymEnv("Hopper-v5")
        env.set_seed(0)
        a = env.rollout(40, break_when_any_done=False)
        b = env.rollout(40, break_when_any_done=False)
        env.close()
        return a, b

    def test_tensordict_and_buffer(self):
        a, b = self._rollouts()
        flat = torch.cat([a, b])
        rb_td = load_offline_dataset(flat).transitions
        assert torch.equal(rb_td["observation"], flat["observation"].float())
        assert torch.equal(rb_td["next", "observation"], flat["next", "observation"].float())
        assert rb_td["episode"].max() >= 1  # the concatenation point is not an episode end ...
        # ... unless flagged: the stacked [2, T] layout closes each row.
        stacked = torch.stack([a, b])
        data = load_offline_dataset(stacked).transitions
        assert data.shape[0] == 80
        assert bool(data["next", "done"][39]) and bool(data["next", "done"][79])
        assert torch.equal(data["observation"][40:], b["observation"].float())

        buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        buffer.extend(flat)
        from_buffer = load_offline_dataset(buffer).transitions
        _assert_same(rb_td, from_buffer)

    def test_plain_replay_buffer_of_tensordicts(self):
        a, _ = self._rollouts()
        rb = ReplayBuffer(storage=LazyTensorStorage(50))
        rb.extend(a)
        assert load_offline_dataset(rb).metadata["steps"] == 40

    def test_return_targets_key(self, hopper_files):
        rb = load_offline_dataset(hopper_files["d4rl"], discount=0.99, terminal_penalty=-100.0)
        data = rb.transitions
        last = data["next", "done"].squeeze(-1)
        r = data["next", "reward"].squeeze(-1) - 100.0 * data["next", "terminated"].squeeze(-1)
        # at an episode's last step the return is its (penalised) reward
        assert torch.allclose(data["return_to_go"].squeeze(-1)[last], r[last])


class TestSummary:
    def test_summary_names_the_numbers(self, hopper_files):
        rb = load_offline_dataset(hopper_files["d4rl"], horizon=8, batch_size=4)
        text = rb.summary()
        assert f"{rb.metadata['steps']:,}" in text
        assert "windows (H=8" in text
        assert rb.sample().shape == torch.Size([4, 8])


if __name__ == "__main__":
    import sys

    pytest.main([__file__, "--capture", "no", "--exitfirst"] + sys.argv[1:])


class TestD4RLMaze2DFrame:
    """A real D4RL maze2d file is in D4RL's (row, col) frame; it loads into the PointMaze frame."""

    @staticmethod
    def _to_d4rl_frame(arrays, spec):
        """The inverse map, written out independently: PointMaze (x, y) → D4RL (x_d, y_d)."""
        rows, cols = spec.shape

        def position(p):
            return np.stack([rows / 2 - p[..., 1] - 0.7, p[..., 0] - 0.7 + cols / 2], -1)

        def rotate(v):  # (v_x, v_y) = (v_y_d, -v_x_d)  =>  (v_x_d, v_y_d) = (-v_y, v_x)
            return np.stack([-v[..., 1], v[..., 0]], -1)

        out = dict(arrays)
        for key in ("observations", "next_observations"):
            if key in arrays:
                obs = arrays[key]
                out[key] = np.concatenate([position(obs[:, :2]), rotate(obs[:, 2:4])], -1).astype(
                    np.float32
                )
        out["actions"] = rotate(arrays["actions"]).astype(np.float32)
        return out

    def test_a_file_in_d4rls_frame_loads_as_the_generated_data(self, tmp_path):
        from torchrl_dadp.data import load_offline_dataset
        from torchrl_dadp.data.formats import write_d4rl_hdf5
        from torchrl_dadp.data.generation.maze2d import generate_maze2d
        from torchrl_dadp.envs import MAZES, maze2d_frame_of

        spec = MAZES["umaze"]
        arrays, _ = generate_maze2d("umaze", steps=3000, seed=0)
        arrays = {k: v for k, v in arrays.items() if not k.startswith("infos/")}
        d4rl = self._to_d4rl_frame(arrays, spec)
        assert maze2d_frame_of(d4rl) == "d4rl" and maze2d_frame_of(arrays) == "pointmaze"
        # D4RL's integer point of its U-Maze goal cell (1, 1) is our evaluation goal
        path = write_d4rl_hdf5(tmp_path / "maze2d-umaze-sparse-v1.hdf5", d4rl)
        ours = load_offline_dataset(arrays, maze="umaze")
        for frame in ("auto", "d4rl"):
            theirs = load_offline_dataset(path, maze="umaze", maze2d_frame=frame)
            assert theirs.metadata["maze2d_frame"].startswith("d4rl (row, col) converted")
            for key in ("observation", "action", ("next", "observation")):
                torch.testing.assert_close(
                    theirs.transitions[key], ours.transitions[key], atol=2e-6, rtol=0
                )
        # the same file read as stored, or a PointMaze file: unchanged
        kept = load_offline_dataset(path, maze="umaze", maze2d_frame="pointmaze")
        assert kept.metadata["maze2d_frame"] == "pointmaze (as stored)"
        assert not torch.allclose(kept.transitions["observation"], ours.transitions["observation"])
        from torchrl_dadp.envs import d4rl_maze2d_to_pointmaze

        goal = d4rl_maze2d_to_pointmaze(
            {"observations": np.array([[1.0, 1.0, 0.0, 0.0]]), "actions": np.zeros((1, 2))}, "umaze"
        )["observations"][0, :2]
        np.testing.assert_allclose(goal, spec.eval_goal, atol=1e-12)

    def test_bad_frame_arguments(self, tmp_path):
        from torchrl_dadp.data import load_offline_dataset
        from torchrl_dadp.data.generation.maze2d import generate_maze2d

        arrays, _ = generate_maze2d("umaze", steps=500, seed=0)
        with pytest.raises(ValueError, match="maze2d_frame='rowcol': expected"):
            load_offline_dataset(arrays, maze="umaze", maze2d_frame="rowcol")
        with pytest.raises(ValueError, match="maze='spiral': expected one of"):
            load_offline_dataset(arrays, maze="spiral")


# --- files that would load silently wrong ----------------------------------------------------


def _small_arrays(n=20):
    rng = np.random.default_rng(0)
    return {
        "observations": rng.normal(size=(n, 3)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, np.float32),
        "timeouts": (np.arange(n) % 10 == 9).astype(np.float32),
    }


@pytest.mark.parametrize("key", ["terminals", "timeouts"])
@pytest.mark.parametrize("bad", [float("nan"), 0.5, 2.0, -1.0])
def test_flags_that_are_not_zero_or_one_are_refused(tmp_path, key, bad):
    import h5py

    arrays = _small_arrays()
    arrays[key][7] = bad
    path = tmp_path / "bad.hdf5"
    with h5py.File(path, "w") as f:
        for k, v in arrays.items():
            f.create_dataset(k, data=v)
    with pytest.raises(
        Exception,
        match=rf"{path}: '{key}' holds 1 value\(s\) that are not 0 or 1, first (nan|{bad}|np\.float32\({bad}\)) at step 7",
    ) as err:
        load_offline_dataset(path)
    from torchrl_dadp.data import DatasetError

    assert isinstance(err.value, DatasetError)


def test_flags_of_another_type_or_length_are_refused():
    from torchrl_dadp.data import DatasetError

    arrays = _small_arrays()
    arrays["terminals"] = np.array(["no"] * 20)
    with pytest.raises(DatasetError, match=r"'terminals' holds <U2 values; expected booleans"):
        load_offline_dataset(arrays)
    arrays = _small_arrays()
    arrays["timeouts"] = np.zeros((20, 2))
    with pytest.raises(DatasetError, match=r"'timeouts' has (20 rows|shape \[20, 2\])"):
        load_offline_dataset(arrays)
    ok = _small_arrays()  # 0 / 1 floats and booleans both load, as the same flags
    ok_bool = {**ok, "timeouts": ok["timeouts"].astype(bool)}
    a, b = load_offline_dataset(ok).transitions, load_offline_dataset(ok_bool).transitions
    assert torch.equal(a["next", "truncated"], b["next", "truncated"])
    assert int(a["next", "truncated"].sum()) == 2


def test_next_observations_of_another_width_are_refused():
    from torchrl_dadp.data import DatasetError

    arrays = _small_arrays()
    arrays["next_observations"] = np.zeros((20, 4), np.float32)
    with pytest.raises(
        DatasetError,
        match=r"'next_observations' has shape \[20, 4\] but 'observations' has \[20, 3\]",
    ):
        load_offline_dataset(arrays)
    arrays["next_observations"] = np.zeros((60,), np.float32)  # same size, another layout
    with pytest.raises(DatasetError, match=r"'next_observations' has (60 rows|shape \[60)"):
        load_offline_dataset(arrays)


def test_unused_and_string_fields_are_not_read(tmp_path):
    import h5py

    from torchrl_dadp.data import read_d4rl_hdf5

    arrays = _small_arrays()
    path = tmp_path / "extra.hdf5"
    with h5py.File(path, "w") as f:
        for k, v in arrays.items():
            f.create_dataset(k, data=v)
        f.create_dataset("infos/qpos", data=np.ones((20, 2), np.float32))
        f.create_dataset("infos/note", data=np.array([b"text"] * 20))  # a string field
        f.create_dataset("logits_of_another_tool", data=np.ones((20, 1000), np.float32))
    used = read_d4rl_hdf5(path, used_only=True)
    assert sorted(used) == sorted([*arrays, "infos/qpos"])
    assert "logits_of_another_tool" in read_d4rl_hdf5(path)  # everything, when asked
    data = load_offline_dataset(path).transitions
    assert data["info", "qpos"].shape == (data.shape[0], 2) and (data["info", "qpos"] == 1).all()
    assert "note" not in data["info"].keys()
