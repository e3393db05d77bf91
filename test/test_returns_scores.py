"""Return targets (closed form) and normalized scores (D4RL / Minari constants)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torchrl_dadp.data import (
    discounted_returns,
    normalized_score,
    reference_score,
    register_reference_score,
)


def _loop_returns(reward, episode, discount, terminated=None, penalty=0.0):
    out = torch.zeros_like(reward, dtype=torch.float64)
    r = reward.double() + (penalty * terminated.double() if terminated is not None else 0)
    for t in reversed(range(len(r))):
        nxt = out[t + 1] if t + 1 < len(r) and episode[t + 1] == episode[t] else 0.0
        out[t] = r[t] + discount * nxt
    return out


@pytest.mark.parametrize("discount", [0.0, 0.5, 0.99, 0.997, 1.0])
def test_discounted_returns_match_loop(discount):
    g = torch.Generator().manual_seed(0)
    n = 3000
    reward = torch.rand(n, generator=g)
    episode = torch.sort(torch.randint(0, 40, (n,), generator=g)).values
    terminated = torch.zeros(n, dtype=torch.bool)
    terminated[(episode[1:] != episode[:-1]).nonzero().squeeze(-1)[::2]] = True
    got = discounted_returns(
        reward, episode, discount=discount, terminated=terminated, terminal_penalty=-100.0
    )
    want = _loop_returns(reward, episode, discount, terminated, -100.0)
    assert torch.allclose(got.double(), want, rtol=1e-5, atol=1e-3)


def test_geometric_series_closed_form():
    n, gamma = 200, 0.99
    got = discounted_returns(torch.ones(n, 1), torch.zeros(n, dtype=torch.long), discount=gamma)
    t = torch.arange(n, dtype=torch.float64)
    want = (1 - gamma ** (n - t)) / (1 - gamma)
    assert got.shape == (n, 1)
    assert torch.allclose(got.squeeze(-1).double(), want, rtol=1e-5)


def test_bad_discount():
    with pytest.raises(ValueError, match="discount"):
        discounted_returns(torch.ones(3), torch.zeros(3, dtype=torch.long), discount=1.5)


@pytest.mark.parametrize(
    "name,lo,hi",
    [
        ("maze2d-umaze-v1", 23.85, 161.86),
        ("maze2d-medium-v1", 13.13, 277.39),
        ("maze2d-large-v1", 6.7, 273.99),
        ("hopper-medium-v2", -20.272305, 3234.3),
        ("halfcheetah-medium-expert-v2", -280.178953, 12135.0),
        ("walker2d-medium-replay-v2", 1.629008, 4592.3),
        ("Hopper-v5", -20.272305, 3234.3),
        ("D4RL/pointmaze/umaze-v2", 13.49, 218.70),
        ("D4RL/pointmaze/medium-v2", 17.66, 361.05),
        ("D4RL/pointmaze/large-v2", 3.55, 462.26),
    ],
)
def test_reference_constants(name, lo, hi):
    ref = reference_score(name)
    assert (ref.min, ref.max) == (lo, hi)
    assert normalized_score(name, lo) == 0.0
    assert normalized_score(name, hi) == pytest.approx(100.0)
    assert normalized_score(name, (lo + hi) / 2) == pytest.approx(50.0)


def test_score_types():
    arr = normalized_score("hopper", np.array([-20.272305, 3234.3]))
    assert np.allclose(arr, [0, 100])
    t = normalized_score("hopper", torch.tensor([3234.3]))
    assert isinstance(t, torch.Tensor) and torch.allclose(t, torch.tensor([100.0]))


def test_unknown_name_lists_known():
    with pytest.raises(
        ValueError, match="no reference scores for 'ant-medium-v2'.*maze2d-umaze-v1"
    ):
        normalized_score("ant-medium-v2", 1.0)


def test_register_reference_score(monkeypatch):
    from torchrl_dadp import scores

    monkeypatch.setattr(scores, "_REFERENCES", dict(scores._REFERENCES))  # left as it was
    register_reference_score("my-maze-v0", 1.0, 11.0, source="test")
    assert normalized_score("my-maze-v0", 6.0) == 50.0
    with pytest.raises(ValueError, match="exist"):
        register_reference_score("my-maze-v0", 0.0, 2.0, source="test")
    with pytest.raises(ValueError, match="ref_max > ref_min"):
        register_reference_score("bad-v0", 2.0, 1.0, source="test")


def test_bootstrap_interval_matches_the_normal_interval_of_a_large_sample():
    """For n = 400 draws the percentile bootstrap of the mean approaches mean ± 1.96 s / √n."""
    import numpy as np

    from torchrl_dadp.envs import bootstrap_interval

    values = np.random.default_rng(3).normal(10.0, 2.0, size=400)
    lo, hi = bootstrap_interval(values, samples=4000, seed=0)
    half = 1.96 * values.std(ddof=1) / np.sqrt(len(values))
    assert lo == pytest.approx(values.mean() - half, abs=0.04)
    assert hi == pytest.approx(values.mean() + half, abs=0.04)
    assert bootstrap_interval([5.0] * 10) == (5.0, 5.0)  # no spread, no interval
    wide = bootstrap_interval(values, confidence=0.99, samples=4000, seed=0)
    assert wide[0] < lo and wide[1] > hi


def test_linear_beta_schedule_is_ddpms():
    import torch

    from torchrl_dadp.modules.diffusion.schedules import linear_beta_schedule

    betas = linear_beta_schedule(1000)
    assert betas.dtype == torch.float64 and betas.shape == (1000,)
    assert betas[0].item() == pytest.approx(1e-4) and betas[-1].item() == pytest.approx(2e-2)
    torch.testing.assert_close(
        betas.diff(), torch.full((999,), (2e-2 - 1e-4) / 999, dtype=torch.float64)
    )
    # DDPM's ᾱ_T at T = 1000 is about 4.0e-5 (Ho et al., 2020)
    assert torch.cumprod(1 - betas, 0)[-1].item() == pytest.approx(4.04e-5, rel=0.02)
    with pytest.raises(ValueError, match="num_steps must be positive"):
        linear_beta_schedule(0)
