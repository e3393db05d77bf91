"""Episode boundaries, Maze2D re-segmentation and trajectory windows."""

from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDict

from torchrl_dadp.data import (
    TrajectoryWindowSampler,
    episode_ids_from_ends,
    episode_lengths,
    goal_departures,
    load_offline_dataset,
    window_statistics,
)


def _stream(lengths, *, terminated_last=False):
    """A TED stream whose observation is the global step index (easy to check continuity)."""
    n = sum(lengths)
    ends = torch.zeros(n, dtype=torch.bool)
    ends[torch.tensor(lengths).cumsum(0) - 1] = True
    obs = torch.arange(n, dtype=torch.float32).unsqueeze(-1)
    return TensorDict(
        {
            "observation": obs,
            "action": torch.randn(n, 2),
            "next": {
                "observation": obs + 1,
                "reward": torch.ones(n, 1),
                "terminated": (ends & terminated_last).unsqueeze(-1),
                "truncated": (ends & (not terminated_last)).unsqueeze(-1),
                "done": ends.unsqueeze(-1),
            },
        },
        [n],
    )


class TestEpisodes:
    def test_ids_and_lengths(self):
        ends = torch.tensor([0, 0, 1, 1, 0, 0, 0], dtype=torch.bool)
        ids = episode_ids_from_ends(ends)
        assert ids.tolist() == [0, 0, 0, 1, 2, 2, 2]
        assert episode_lengths(ids).tolist() == [3, 1, 3]

    def test_terminals_and_timeouts_end_episodes(self, tmp_path):
        from torchrl_dadp.data import write_d4rl_hdf5

        n = 10
        arrays = {
            "observations": torch.randn(n, 3).numpy(),
            "next_observations": torch.randn(n, 3).numpy(),
            "actions": torch.randn(n, 1).numpy(),
            "rewards": torch.randn(n).numpy(),
            "terminals": torch.tensor([0, 0, 1, 0, 0, 0, 0, 0, 0, 0], dtype=torch.bool).numpy(),
            "timeouts": torch.tensor([0, 0, 0, 0, 0, 1, 0, 0, 0, 0], dtype=torch.bool).numpy(),
        }
        rb = load_offline_dataset(write_d4rl_hdf5(tmp_path / "b.hdf5", arrays))
        data = rb.transitions
        assert data["episode"].tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 2]
        assert data["next", "terminated"].squeeze(-1).nonzero().squeeze(-1).tolist() == [2]
        # the timeout and the end of the file are truncations
        assert data["next", "truncated"].squeeze(-1).nonzero().squeeze(-1).tolist() == [5, 9]

    def test_goal_departures_rule(self):
        goal = (1.0, 1.0)
        # in, in, out, out, in, out
        pos = torch.tensor([[1.0, 1.2], [1.3, 1.0], [2.0, 2.0], [0.0, 0.0], [1.0, 1.0], [5.0, 5.0]])
        assert goal_departures(pos, goal).tolist() == [False, True, False, False, True, False]
        # the radius is inclusive: distance exactly 0.5 counts as at the goal
        pos = torch.tensor([[1.5, 1.0], [2.0, 1.0]])
        assert goal_departures(pos, goal).tolist() == [True, False]

    def test_maze2d_resegmentation_option(self):
        # positions walk away from the goal at steps 3 and 7; stored boundaries ignored
        xy = torch.tensor(
            [[3, 3], [1, 1], [1, 1], [1, 1], [3, 3], [3, 3], [1, 1], [1, 1], [3, 3], [3, 3]],
            dtype=torch.float32,
        )
        data = _stream([5, 5])
        data["observation"] = torch.cat([xy, torch.zeros(10, 2)], -1)
        data["next", "observation"] = data["observation"].roll(-1, 0)
        rb = load_offline_dataset(data, maze2d_goal=(1.0, 1.0))
        assert rb.transitions["episode"].tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 2, 2]
        assert "goal departures" in rb.metadata["segmentation"]
        assert load_offline_dataset(data).transitions["episode"].tolist() == [0] * 5 + [1] * 5


class TestWindows:
    def test_continuity_and_no_crossing(self):
        data = _stream([7, 30, 12, 3, 50])
        rb = load_offline_dataset(data, horizon=6, batch_size=256)
        batch = rb.sample()
        assert batch.shape == torch.Size([256, 6])
        # inside a window observation[t+1] == next.observation[t]
        assert torch.equal(batch["observation"][:, 1:], batch["next", "observation"][:, :-1])
        # one episode per window
        assert (batch["episode"] == batch["episode"][:, :1]).all()
        # strict policy: the 3-step episode never appears
        assert not (batch["episode"] == 3).any()

    def test_uniform_over_windows(self):
        torch.manual_seed(0)
        lengths = [10, 100]
        horizon = 5
        rb = load_offline_dataset(_stream(lengths), horizon=horizon, batch_size=4000)
        first_episode = rb.sample()["episode"][:, 0]
        frac_short = (first_episode == 0).double().mean().item()
        expected = (10 - horizon + 1) / ((10 - horizon + 1) + (100 - horizon + 1))
        se = (expected * (1 - expected) / 4000) ** 0.5  # binomial s.e. of 4000 windows: 0.0037
        assert abs(frac_short - expected) < 4 * se  # episode-uniform would give 0.5
        episode_uniform = TrajectoryWindowSampler(horizon, weighting="episode")
        rb.set_sampler(episode_uniform)
        frac = (rb.sample()["episode"][:, 0] == 0).double().mean().item()
        assert abs(frac - 0.5) < 0.05

    def test_padding_policy_mask(self):
        torch.manual_seed(0)
        lengths = [3, 8]
        rb = load_offline_dataset(_stream(lengths), horizon=5, batch_size=512, pad=True)
        batch = rb.sample()
        mask = batch["collector", "mask"]
        assert batch.shape == torch.Size([512, 5]) and mask.shape == torch.Size([512, 5])
        start = batch["observation"][:, 0, 0].long()
        ends = torch.tensor([2, 10])  # last global step of each episode
        ep_end = ends[batch["episode"][:, 0]]
        valid_len = (ep_end - start + 1).clamp_max(5)
        expected = torch.arange(5).unsqueeze(0) < valid_len.unsqueeze(1)
        assert torch.equal(mask, expected)
        # padding repeats the last valid step and never leaves the episode
        assert (batch["episode"] == batch["episode"][:, :1]).all()
        assert torch.equal(
            batch["observation"][:, 1:][mask[:, 1:]],
            batch["next", "observation"][:, :-1][mask[:, 1:]],
        )
        # the short episode is sampled with padding (starts anywhere in it)
        assert (batch["episode"][:, 0] == 0).any()

    def test_usable_steps_reported_and_warned(self):
        data = _stream([4, 4, 4, 20])
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            rb = load_offline_dataset(data, horizon=8, batch_size=2)
        w = rb.metadata["windows"]
        assert (w["usable_steps"], w["steps"], w["usable_episodes"], w["windows"]) == (
            20,
            32,
            1,
            13,
        )
        with pytest.warns(UserWarning, match=r"only 20 of 44 steps \(45.5%\)"):
            load_offline_dataset(_stream([4, 4, 4, 20, 12]), horizon=13, batch_size=2)

    def test_window_statistics_pad(self):
        stats = window_statistics(torch.tensor([3, 8]), 5, pad=True)
        assert (
            stats["windows"] == 11 and stats["usable_steps"] == 11 and stats["usable_episodes"] == 1
        )


if __name__ == "__main__":
    import sys

    pytest.main([__file__, "--capture", "no", "--exitfirst"] + sys.argv[1:])


def test_window_sampler_keeps_the_base_batch_size_multiplier():
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_dadp.data import TrajectoryWindowSampler

    episode = torch.tensor([0] * 6 + [1] * 8)
    td = TensorDict({"step": torch.arange(14), "episode": episode}, [14])
    sampler = TrajectoryWindowSampler(4)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(14), sampler=sampler, batch_size=8)
    rb.extend(td)
    assert rb.sample().shape == (2, 4)
    sampler._batch_size_multiplier = 3  # as TorchRL's SliceSampler scales a requested batch
    assert rb.sample().shape == (6, 4)
