"""Normalizers: closed-form statistics, masks, round trips, state_dict, buffer and env use."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv

from torchrl_dadp.data import (
    GaussianNormalizer,
    LimitsNormalizer,
    fit_normalizers,
    load_offline_dataset,
)


@pytest.mark.parametrize("cls", [GaussianNormalizer, LimitsNormalizer])
def test_round_trip(cls):
    x = torch.randn(500, 5) * torch.tensor([1.0, 10.0, 0.1, 3.0, 100.0]) + 7.0
    norm = cls.fit(x)
    assert torch.allclose(norm.denormalize(norm.normalize(x)), x, rtol=1e-5, atol=1e-4)


def test_gaussian_closed_form():
    x = torch.tensor([[1.0, -2.0], [3.0, -2.0], [5.0, -2.0], [7.0, -2.0]])
    norm = GaussianNormalizer.fit(x)
    assert torch.allclose(norm.loc, torch.tensor([4.0, -2.0]))
    assert torch.allclose(norm.scale[0], torch.tensor(5.0).sqrt())  # population std
    # zero-variance dimension: no division by zero, maps to 0, inverts to the constant
    assert torch.isfinite(norm.normalize(x)).all()
    assert torch.equal(norm.normalize(x)[:, 1], torch.zeros(4))
    assert torch.allclose(norm.denormalize(norm.normalize(x))[:, 1], x[:, 1])


def test_limits_maps_to_unit_interval_and_clips_inverse():
    x = torch.rand(1000, 3) * 8 - 2
    norm = LimitsNormalizer.fit(x)
    y = norm.normalize(x)
    assert torch.allclose(y.min(0).values, -torch.ones(3)) and torch.allclose(
        y.max(0).values, torch.ones(3)
    )
    assert torch.allclose(norm.denormalize(torch.full((1, 3), 5.0)), x.max(0).values)
    assert torch.allclose(
        LimitsNormalizer.fit(x).to_transform().denormalize(torch.full((1, 3), 5.0)), x.max(0).values
    )


def test_fit_on_valid_steps_only():
    x = torch.cat([torch.randn(100, 2), torch.full((50, 2), 1e6)])  # padding = huge values
    mask = torch.arange(150) < 100
    norm = GaussianNormalizer.fit(x, mask=mask)
    assert torch.allclose(norm.loc, x[:100].mean(0)) and norm.scale.max() < 10
    td = TensorDict({"observation": x.reshape(15, 10, 2), "m": mask.reshape(15, 10)}, [15, 10])
    norms = fit_normalizers(td, {"observation": "gaussian"}, mask="m")
    assert torch.allclose(norms[0].loc, norm.loc)


def test_state_dict_round_trip():
    x = torch.randn(64, 4)
    norm = GaussianNormalizer.fit(x, in_keys=["observation", ("next", "observation")])
    fresh = GaussianNormalizer(
        torch.zeros(4), torch.ones(4), in_keys=["observation", ("next", "observation")]
    )
    fresh.load_state_dict(norm.state_dict())
    assert torch.equal(fresh.normalize(x), norm.normalize(x))


def test_buffer_transform_normalizes_windows(hopper_files):
    rb = load_offline_dataset(hopper_files["d4rl"], horizon=8, batch_size=16)
    data = rb.transitions
    norms = fit_normalizers(data, {"observation": "gaussian", "action": "limits"})
    rb.append_transform(norms)
    batch = rb.sample()
    obs_norm = norms[0]
    # normalizing the stored transitions gives zero mean / unit std per dimension
    z = obs_norm.normalize(data["observation"])
    assert torch.allclose(z.mean(0), torch.zeros(z.shape[-1]), atol=1e-4)
    assert torch.allclose(z.std(0, correction=0), torch.ones(z.shape[-1]), atol=1e-3)
    # the sampled window is normalized on both observation keys
    assert torch.allclose(
        batch["observation"][:, 1:], batch["next", "observation"][:, :-1], atol=1e-6
    )
    assert batch["action"].abs().max() <= 1.0 + 1e-6
    assert batch["observation"].abs().max() < 50


def test_env_transform_uses_same_statistics():
    env = GymEnv("Hopper-v5")
    rollout = env.rollout(50)
    act_norm = LimitsNormalizer.fit(torch.tensor([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]]))
    obs_norm = GaussianNormalizer.fit(rollout["observation"].float())
    tenv = TransformedEnv(env, DoubleToFloat())
    tenv.append_transform(obs_norm.to_transform(in_keys=["observation"]))
    tenv.append_transform(act_norm.to_transform(in_keys_inv=["action"]))
    env.set_seed(3)
    raw = env.reset()["observation"].float()
    tenv.set_seed(3)
    td = tenv.reset()
    assert torch.allclose(td["observation"], obs_norm.normalize(raw), atol=1e-5)
    # a normalized action of +1 is executed as the raw action 0.5
    td["action"] = torch.ones(3)
    inv = tenv.transform.inv(td.clone())
    assert torch.allclose(inv["action"], torch.full((3,), 0.5))
    env.close()
