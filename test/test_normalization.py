"""Normalizers: closed-form statistics, masks, round trips, state_dict, buffer and env use; the
normalization boundary (``Normalization``) that every part of the package goes through."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv

from torchrl_dadp.data import (
    GaussianNormalizer,
    LimitsNormalizer,
    Normalization,
    fit_normalizers,
    load_offline_dataset,
)
from torchrl_dadp.modules import TransitionLayout
from torchrl_dadp.normalization import as_normalization


@pytest.mark.parametrize("cls", [GaussianNormalizer, LimitsNormalizer])
def test_round_trip(cls):
    """The fitted statistics do what their kind promises on the data they were fitted on (zero
    mean and unit population std; the range onto [-1, 1]), and the inverse gives the data back."""
    x = torch.randn(500, 5) * torch.tensor([1.0, 10.0, 0.1, 3.0, 100.0]) + 7.0
    norm = cls.fit(x)
    z = norm.normalize(x)
    if cls is GaussianNormalizer:
        torch.testing.assert_close(z.mean(0), torch.zeros(5), atol=1e-5, rtol=0)
        torch.testing.assert_close(z.std(0, correction=0), torch.ones(5), atol=1e-5, rtol=0)
    else:
        torch.testing.assert_close(z.min(0).values, -torch.ones(5), atol=1e-6, rtol=0)
        torch.testing.assert_close(z.max(0).values, torch.ones(5), atol=1e-6, rtol=0)
    assert torch.allclose(norm.denormalize(z), x, rtol=1e-5, atol=1e-4)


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


# --- the normalization boundary ---------------------------------------------


def _boundary():
    obs = GaussianNormalizer(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([2.0, 4.0, 0.5]))
    act = LimitsNormalizer(torch.tensor([0.5]), torch.tensor([0.25]))
    return Normalization(observation=obs, action=act)


def test_boundary_normalizes_tensors_and_plans_in_closed_form():
    norm = _boundary()
    x = torch.tensor([[3.0, 6.0, 3.5]])
    assert torch.equal(norm.normalize("observation", x), torch.tensor([[1.0, 1.0, 1.0]]))
    assert torch.equal(norm.denormalize("observation", torch.ones(1, 3)), x)
    assert torch.equal(norm.normalize("action", torch.tensor([1.0])), torch.tensor([2.0]))
    # the action's limits inverse clamps to [-1, 1] (Diffuser's unnormalize)
    assert torch.equal(norm.denormalize("action", torch.tensor([2.0])), torch.tensor([0.75]))
    # a field it does not hold passes unchanged
    assert torch.equal(norm.normalize("goal", x), x)
    # packed plans: Diffuser's [action | observation], each part with its own statistics
    layout = TransitionLayout(3, 1)
    plan = layout.pack(x[None].expand(1, 2, 3), torch.tensor([[[1.0], [0.5]]]))
    normalized = norm.normalize_plans(plan, layout)
    assert torch.equal(normalized[0, :, 0], torch.tensor([2.0, 0.0]))  # the action column
    assert torch.equal(normalized[0, :, 1:], torch.ones(2, 3))
    assert torch.equal(
        norm.denormalize_plans(layout.pack(torch.ones(1, 2, 3), torch.zeros(1, 2, 1)), layout)[
            0, :, 1:
        ],
        x.expand(2, 3),
    )


def test_boundary_is_a_transform_on_its_own_keys():
    obs = GaussianNormalizer(torch.zeros(2), torch.full((2,), 2.0), in_keys=[("agent", "obs")])
    norm = Normalization(observation=obs)
    td = TensorDict(
        {("agent", "obs"): torch.full((4, 2), 4.0), "observation": torch.full((4, 2), 4.0)}, [4]
    )
    out = norm(td)
    assert torch.equal(out["agent", "obs"], torch.full((4, 2), 2.0))
    assert torch.equal(out["observation"], torch.full((4, 2), 4.0))  # not one of its keys


def test_unkeyed_normalizers_take_the_keys_of_their_field():
    """A normalizer fitted without in_keys transforms "observation" by default; held for the
    action it must not normalize the observation with the action's statistics."""
    obs = LimitsNormalizer.fit(torch.tensor([[0.0], [4.0]]))
    act = LimitsNormalizer.fit(torch.tensor([[-2.0], [2.0]]))
    assert obs.in_keys == ["observation"] and act.in_keys == ["observation"]
    norm = Normalization(observation=obs, action=act)
    assert norm["observation"].in_keys == ["observation", ("next", "observation")]
    assert norm["action"].in_keys == ["action"]
    td = TensorDict(
        {
            "observation": torch.tensor([[4.0]]),
            "action": torch.tensor([[1.0]]),
            "next": {"observation": torch.tensor([[0.0]])},
        },
        [1],
    )
    out = norm(td)
    assert out["observation"].item() == 1.0 and out["next", "observation"].item() == -1.0
    assert out["action"].item() == 0.5


def test_tolerant_copy_skips_missing_keys_and_the_original_does_not():
    norm = _boundary()
    window = TensorDict({"observation": torch.full((2, 3), 1.0), "action": torch.zeros(2, 1)}, [2])
    with pytest.raises(KeyError):
        norm(window.clone())  # no ("next", "observation")
    out = norm.tolerant()(window.clone())
    assert torch.equal(out["observation"], torch.tensor([[0.0, -0.25, -4.0]]).expand(2, 3))
    assert not norm["observation"].missing_tolerance  # the copy changed nothing of the original


def test_boundary_state_round_trip_and_old_files():
    norm = _boundary()
    state = norm.state()
    back = Normalization.from_state(state)
    assert list(back.fields) == ["observation", "action"]
    assert type(back["action"]) is LimitsNormalizer
    x = torch.randn(7, 3)
    assert torch.equal(back.normalize("observation", x), norm.normalize("observation", x))
    assert back["observation"].in_keys == norm["observation"].in_keys
    # a checkpoint written before in_keys were recorded: the fields' default keys
    for entry in state.values():
        entry.pop("in_keys")
    old = Normalization.from_state(state)
    assert old["observation"].in_keys == ["observation", ("next", "observation")]
    assert old["action"].in_keys == ["action"]
    state["action"]["kind"] = "minmax"
    with pytest.raises(ValueError, match="'action': unknown kind 'minmax'"):
        Normalization.from_state(state)


def test_as_normalization_and_missing_fields():
    assert as_normalization(None).fields == {}
    norm = _boundary()
    assert as_normalization(norm) is norm
    mapped = as_normalization({"observation": norm["observation"]})
    assert list(mapped.fields) == ["observation"]
    with pytest.raises(KeyError, match="no 'action' normalizer"):
        mapped["action"]
    with pytest.raises(TypeError, match="a Normalization"):
        as_normalization(3.0)


def test_one_normalization_object_through_the_planner():
    """The planner's proposal, its inverse action rule and check_plans read one object."""
    from torchrl_dadp.modules import (
        DADPPlanner,
        InverseDynamicsVAE,
        TemporalUnet,
        TrajectoryDiffusion,
    )

    layout = TransitionLayout(3, 1)
    model = TrajectoryDiffusion(TemporalUnet(4, dim=8, dim_mults=(1, 2)), layout, num_steps=3)
    norm = _boundary()
    vae = InverseDynamicsVAE(3, 1, hidden_dim=8, latent_dim=2)
    planner = DADPPlanner(
        model, horizon=4, action_mode="inverse", inverse_vae=vae, normalization=norm
    )
    assert planner.normalization is norm
    assert planner.proposal.normalization is norm
    assert planner.action_rule.normalization is norm
    # the inverse rule's action: M_i on the normalized states, de-normalized by the same object
    s, target = torch.tensor([[3.0, 6.0, 3.5]]), torch.tensor([[1.0, 2.0, 3.0]])
    states = s[:, None].repeat(1, 4, 1)
    states[:, 1] = target
    plan = layout.pack(states, torch.zeros(1, 4, 1))
    action, _ = planner.action_rule(
        s, plan, torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.long)
    )
    with torch.no_grad():
        expected = vae.predict(torch.ones(1, 3), torch.zeros(1, 3))
    assert torch.allclose(action, norm.denormalize("action", expected))
