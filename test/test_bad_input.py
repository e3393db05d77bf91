"""Every malformed dataset raises one clear error naming the file, key or value."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import d4rl_arrays
from tensordict import TensorDict

from torchrl_dadp.data import DatasetError, load_offline_dataset, write_d4rl_hdf5


@pytest.fixture
def arrays(hopper_episodes):
    return d4rl_arrays(hopper_episodes[:4])


def _write(tmp_path, arrays, name="bad.hdf5"):
    return write_d4rl_hdf5(tmp_path / name, arrays)


def test_missing_file(tmp_path):
    path = tmp_path / "nope.hdf5"
    with pytest.raises(FileNotFoundError, match=str(path)):
        load_offline_dataset(path)


def test_not_hdf5(tmp_path):
    path = tmp_path / "corrupt.hdf5"
    path.write_bytes(b"this is not an HDF5 file")
    with pytest.raises(DatasetError, match="corrupt.hdf5: not a readable HDF5 file"):
        load_offline_dataset(path)


@pytest.mark.parametrize("key", ["observations", "actions", "rewards", "terminals"])
def test_missing_required_key(tmp_path, arrays, key):
    del arrays[key]
    path = _write(tmp_path, arrays)
    with pytest.raises(DatasetError, match=rf"bad.hdf5: missing required key\(s\) \['{key}'\]"):
        load_offline_dataset(path)


@pytest.mark.parametrize(
    "key", ["actions", "rewards", "terminals", "timeouts", "next_observations"]
)
def test_mismatched_lengths(tmp_path, arrays, key):
    arrays[key] = arrays[key][:-3]
    n = len(arrays["observations"])
    path = _write(tmp_path, arrays)
    with pytest.raises(DatasetError, match=rf"'{key}' has {n - 3} rows but 'observations' has {n}"):
        load_offline_dataset(path)


@pytest.mark.parametrize("key", ["observations", "actions", "rewards", "next_observations"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_values(tmp_path, arrays, key, value):
    arrays[key] = arrays[key].copy()
    arrays[key][5] = value
    path = _write(tmp_path, arrays)
    with pytest.raises(
        DatasetError, match=rf"'{key}' holds \d+ NaN/Inf value\(s\), first at step 5"
    ):
        load_offline_dataset(path)


def test_empty_dataset(tmp_path, arrays):
    empty = {k: v[:0] for k, v in arrays.items()}
    path = _write(tmp_path, empty)
    with pytest.raises(DatasetError, match="bad.hdf5: the dataset is empty"):
        load_offline_dataset(path)
    with pytest.raises(DatasetError, match="empty"):
        load_offline_dataset(TensorDict({}, [0]))


def test_horizon_longer_than_every_episode(tmp_path, arrays):
    path = _write(tmp_path, arrays)
    longest = int(load_offline_dataset(path).episode_lengths().max())
    with pytest.raises(
        DatasetError,
        match=rf"horizon={longest + 1} is longer than every episode \(longest: {longest}",
    ):
        load_offline_dataset(path, horizon=longest + 1, batch_size=2)
    with pytest.warns(UserWarning, match="appear in a window"):
        rb = load_offline_dataset(path, horizon=longest, batch_size=2)
    assert rb.sample().shape == (2, longest)


@pytest.mark.parametrize("source", ["hf:someone/data", "s3:bucket/key.hdf5", "D4RLX:hopper"])
def test_unknown_prefix(source):
    with pytest.raises(DatasetError, match="unknown source prefix"):
        load_offline_dataset(source)


def test_missing_minari_dataset(tmp_path):
    with pytest.raises(
        FileNotFoundError, match="Minari dataset 'D4RL/pointmaze/umaze-v2' not found"
    ):
        load_offline_dataset("minari:D4RL/pointmaze/umaze-v2", root=tmp_path)


def test_tensordict_missing_keys():
    td = TensorDict({"observation": torch.zeros(4, 2)}, [4])
    with pytest.raises(DatasetError, match=r"missing key\(s\) \['action'"):
        load_offline_dataset(td)


def test_bad_source_type():
    with pytest.raises(TypeError, match="source must be"):
        load_offline_dataset(42)


@pytest.mark.parametrize("horizon", [0, -3, 2.5])
def test_bad_horizon(tmp_path, arrays, horizon):
    path = _write(tmp_path, arrays)
    with pytest.raises(ValueError, match="horizon must be a positive int"):
        load_offline_dataset(path, horizon=horizon, batch_size=2)


def test_write_is_atomic(tmp_path, arrays):
    path = tmp_path / "data.hdf5"
    bad = dict(arrays)
    bad["infos/broken"] = np.array([object()], dtype=object)  # h5py cannot store objects
    with pytest.raises(TypeError):
        write_d4rl_hdf5(path, bad)
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary is left
    write_d4rl_hdf5(path, arrays)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_d4rl_hdf5(path, arrays)
    write_d4rl_hdf5(path, arrays, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.hdf5"]
    import os

    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600


def test_arrays_source(arrays):
    rb = load_offline_dataset(arrays)
    assert rb.metadata["source"] == "arrays" and rb.metadata["steps"] == len(arrays["actions"])
    del arrays["terminals"]
    with pytest.raises(DatasetError, match=r"arrays: missing required key\(s\) \['terminals'\]"):
        load_offline_dataset(arrays)


def test_goals_with_another_row_count_are_refused_not_reshaped(tmp_path, arrays):
    """``desired_goal`` of half the rows and twice the width would reshape to [n, d] silently."""
    n = len(arrays["observations"]) // 2 * 2
    arrays = {k: v[:n] for k, v in arrays.items()}
    arrays["desired_goal"] = np.zeros((n // 2, 4), dtype=np.float32)
    path = _write(tmp_path, arrays)
    with pytest.raises(
        DatasetError, match=rf"'desired_goal' has shape \[{n // 2}, 4\]; expected {n} rows"
    ):
        load_offline_dataset(path)
    arrays["desired_goal"] = np.zeros((n, 2), dtype=np.float32)  # one row per step: read
    assert (
        load_offline_dataset(_write(tmp_path, arrays, "ok.hdf5"))
        .transitions["desired_goal"]
        .shape[0]
        == n
    )


def test_planner_spec_refuses_counts_and_weights_where_it_enters():
    from torchrl_dadp.modules import PlannerSpec

    PlannerSpec(horizon=32, replan_every=None, beta_forward=None)  # the defaults pass
    for change, message in [
        ({"num_candidates": 0}, "num_candidates=0: expected an integer >= 1"),
        ({"replan_every": 0}, r"replan_every=0: expected an integer >= 1, or None"),
        ({"beta_inverse": -1.0}, "beta_inverse=-1.0: expected a finite non-negative number"),
        ({"beta_forward": float("nan")}, "beta_forward=nan: expected a finite"),
        ({"alpha": True}, "alpha=True: expected a finite"),
        ({"horizon": 0}, "horizon=0: expected an integer >= 1"),
        ({"follow_gains": (1.0, float("inf"))}, r"follow_gains=\(1.0, inf\): expected two finite"),
        ({"follow_gains": (1.0,)}, r"follow_gains=\(1.0,\): expected two finite"),
        ({"seed": 1.5}, r"seed=1.5: expected an integer >= 0 \(a seed\)"),
        ({"seed": True}, r"seed=True: expected an integer >= 0"),
        ({"compile": "yes"}, r"compile='yes': expected true or false"),
        ({"goal_key": ""}, r"goal_key='': expected a non-empty entry name, or None"),
    ]:
        with pytest.raises(ValueError, match=message):
            PlannerSpec(**{"horizon": 32, **change})
    with pytest.raises(ValueError, match=r"follow_gains=\(1.0, nan\): expected two finite"):
        PlannerSpec.from_dict({"horizon": 32, "follow_gains": [1, "nan"]})


def test_evaluations_refuse_no_episodes():
    from torchrl_dadp.envs import evaluate_planner, evaluate_policy

    with pytest.raises(ValueError, match="episodes=0: expected an integer >= 1"):
        evaluate_planner(None, None, episodes=0, seed=0)
    with pytest.raises(ValueError, match="num_episodes must be >= 1, got -3"):
        evaluate_policy(None, None, num_episodes=-3, max_steps=1, score_name="x")
