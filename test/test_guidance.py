"""DADP guidance (Eqs. 16–19): closed form, finite differences, effect on sampled plans, constraints."""

from __future__ import annotations

import pytest
import torch

from torchrl_dadp.modules import (
    DADPGuide,
    DynamicsEnergy,
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
)

LAYOUT = TransitionLayout(4, 2)


def _model(num_steps=10):
    torch.manual_seed(0)
    net = TemporalUnet(6, dim=8, dim_mults=(1, 2))
    return TrajectoryDiffusion(net, LAYOUT, num_steps=num_steps)


def _energies(dtype=torch.float32):
    torch.manual_seed(1)
    fwd = DynamicsEnergy(ForwardDynamicsVAE(4, 2, hidden_dim=32, latent_dim=8).to(dtype), LAYOUT)
    inv = DynamicsEnergy(InverseDynamicsVAE(4, 2, hidden_dim=32, latent_dim=8).to(dtype), LAYOUT)
    return fwd, inv


def test_energy_closed_form():
    fwd, inv = _energies()
    x = torch.randn(3, 8, 6)
    obs, act = LAYOUT.unpack(x)
    want_f = ((fwd.vae.predict(obs[:, :-1], act[:, :-1]) - obs[:, 1:]) ** 2).sum((-1, -2))
    want_i = ((inv.vae.predict(obs[:, :-1], obs[:, 1:]) - act[:, :-1]) ** 2).sum((-1, -2))
    torch.testing.assert_close(fwd(x), want_f)
    torch.testing.assert_close(inv(x), want_i)
    # variance weighting has mean 1 over each window
    weighted = DynamicsEnergy(fwd.vae, LAYOUT, weighting="variance")
    torch.testing.assert_close(weighted.weights(x).mean(-1), torch.ones(3))


def test_gradient_matches_finite_differences():
    fwd, inv = _energies(torch.float64)
    J = ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4)).double()
    guide = DADPGuide(
        return_predictor=J,
        forward_energy=fwd,
        inverse_energy=inv,
        lam=0.9,
        beta_forward=0.3,
        beta_inverse=0.2,
    )
    mu = torch.randn(2, 8, 6, dtype=torch.float64)
    t = torch.tensor([4, 4])
    g = guide.gradient(mu, t)
    eps = 1e-6
    for idx in [(0, 0, 0), (0, 3, 2), (1, 7, 5), (1, 4, 1)]:
        up, down = mu.clone(), mu.clone()
        up[idx] += eps
        down[idx] -= eps
        numeric = (guide.objective(up, t)[0].sum() - guide.objective(down, t)[0].sum()) / (2 * eps)
        assert g[idx].item() == pytest.approx(numeric.item(), rel=1e-5, abs=1e-8)


def test_guided_mean_is_mu_plus_alpha_sigma_g():
    fwd, _ = _energies()
    guide = DADPGuide(forward_energy=fwd, beta_forward=0.5, alpha=2.0)
    mu, var, t = torch.randn(2, 8, 6), torch.full((2, 1, 1), 0.05), torch.tensor([3, 3])
    torch.testing.assert_close(guide(mu, var, t), mu + 2.0 * var * guide.gradient(mu, t))


def test_a_guide_with_zero_gradient_equals_unguided_sampling():
    """Through the gradient path (the guide is active: λ > 0), a J whose gradient is zero leaves every
    step's mean as it is: the guided chain is the unguided one, bit for bit."""

    class FlatJ(torch.nn.Module):
        def forward(self, x, t):
            return (x * 0.0).sum((-2, -1))

    model = _model()
    fwd, _ = _energies()
    s0 = torch.randn(4, 4)
    guide = DADPGuide(return_predictor=FlatJ(), forward_energy=fwd, lam=1.0, beta_forward=0.0)
    calls = []
    gradient = guide.gradient
    guide.gradient = lambda mu, t: calls.append(t) or gradient(mu, t)
    assert guide.active
    plain = model.sample(horizon=8, observation=s0, generator=torch.Generator().manual_seed(7))
    guided = model.sample(
        horizon=8, observation=s0, guide=guide, generator=torch.Generator().manual_seed(7)
    )
    assert len(calls) == model.process.num_steps  # g was computed at every step
    assert torch.equal(plain.trajectory, guided.trajectory)


def test_zero_weights_equal_unguided_sampling():
    model = _model()
    fwd, inv = _energies()
    s0 = torch.randn(4, 4)
    guide = DADPGuide(forward_energy=fwd, inverse_energy=inv, beta_forward=0.0, beta_inverse=0.0)
    plain = model.sample(horizon=8, observation=s0, generator=torch.Generator().manual_seed(7))
    guided = model.sample(
        horizon=8, observation=s0, guide=guide, generator=torch.Generator().manual_seed(7)
    )
    assert torch.equal(plain.trajectory, guided.trajectory)


class GaussianDenoiser(torch.nn.Module):
    """The exact ε-prediction for data τ^0 ~ N(0, I): E[ε | τ^i] = √(1 − ᾱ_i) τ^i."""

    transition_dim = 6

    def __init__(self, process):
        super().__init__()
        self.process = process

    def forward(self, x, t):
        from torchrl_dadp.modules.diffusion.process import extract

        return extract(self.process.sqrt_one_minus_alphas_cumprod, t, x.shape) * x


@pytest.mark.parametrize("kind", ["forward", "inverse"])
def test_alignment_lowers_energy_of_sampled_plans(kind):
    # a denoiser that responds to τ^i as a trained one does, so guidance shifts persist
    model = TrajectoryDiffusion(torch.nn.Identity(), LAYOUT, num_steps=20)
    model.denoiser = GaussianDenoiser(model.process)
    fwd, inv = _energies()
    energy = fwd if kind == "forward" else inv
    s0 = torch.randn(32, 4)
    kwargs = (
        {"forward_energy": fwd, "beta_forward": 1.0}
        if kind == "forward"
        else {"inverse_energy": inv, "beta_inverse": 1.0}
    )
    base = model.sample(
        horizon=8, observation=s0, generator=torch.Generator().manual_seed(3)
    ).trajectory
    aligned = model.sample(
        horizon=8,
        observation=s0,
        guide=DADPGuide(**kwargs),
        generator=torch.Generator().manual_seed(3),
    ).trajectory
    with torch.no_grad():
        assert energy(aligned).mean() < 0.5 * energy(base).mean()


def test_constraints_hold_after_every_guided_step():
    model = _model()
    fwd, _ = _energies()
    s0, goal = torch.randn(3, 4), torch.randn(3, 4)
    out = model.sample(
        horizon=8,
        observation=s0,
        goal=goal,
        guide=DADPGuide(forward_energy=fwd, beta_forward=50.0),
        return_chain=True,
    )
    sl = LAYOUT.observation_slice
    for x in out.chain:
        assert torch.equal(x[:, 0, sl], s0) and torch.equal(x[:, -1, sl], goal)


class _RecordingGuide(DADPGuide):
    """A DADP-F guide that keeps every mean it is handed and the energy gradient it computed there."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.seen, self.grads = [], []

    def forward(self, mean, variance, t, context=None):
        self.seen.append(mean.clone())
        self.grads.append(self.gradient(mean, t))
        return super().forward(mean, variance, t, context=context)


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_guide_sees_the_conditioned_mean(sampler):
    """Eq. 20 applied to μ before g: the guide's μ carries s_0 = current state and s_T = goal, and
    E^F's gradient is taken there (the denoiser's raw output at those entries is never trained)."""
    model = _model()
    fwd, _ = _energies()
    torch.manual_seed(4)
    s0, goal = torch.randn(3, 4) * 3, torch.randn(3, 4) * 3
    guide = _RecordingGuide(forward_energy=fwd, beta_forward=1.0)
    steps = None if sampler == "ddpm" else 5
    model.sample(
        horizon=8, observation=s0, goal=goal, guide=guide, sampler=sampler, num_sample_steps=steps
    )
    sl = LAYOUT.observation_slice
    assert len(guide.seen) == (10 if sampler == "ddpm" else 5)
    for mu, grad in zip(guide.seen, guide.grads):
        assert torch.equal(mu[:, 0, sl], s0) and torch.equal(mu[:, -1, sl], goal)
        # the gradient at a_0 is the one of the true s_0: recompute it from the pinned mean
        pinned = mu.clone()
        pinned[:, 0, sl], pinned[:, -1, sl] = s0, goal
        mu_req = pinned.requires_grad_(True)
        (expected,) = torch.autograd.grad(-fwd(mu_req).sum(), mu_req)
        torch.testing.assert_close(grad, expected)


def test_non_finite_gradient_is_skipped_with_warning():
    fwd, _ = _energies()
    guide = DADPGuide(forward_energy=fwd, beta_forward=1.0)
    mu = torch.randn(2, 8, 6)
    mu[1, 2, 3] = float("nan")
    with pytest.warns(RuntimeWarning, match="non-finite gradient for 1 trajectories"):
        out = guide(mu, torch.full((2, 1, 1), 0.1), torch.tensor([2, 2]))
    assert torch.equal(out[1][~torch.isnan(mu[1])], mu[1][~torch.isnan(mu[1])])
    assert guide.skipped == 1


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"beta_forward": -0.1}, "beta_forward must be a finite non-negative"),
        ({"lam": float("nan")}, "lam must be a finite non-negative"),
        ({"beta_inverse": 1.0}, "beta_inverse=1.0 > 0 needs its model"),
        ({"lam": 1.0}, "lam=1.0 > 0 needs its model"),
    ],
)
def test_bad_weights(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DADPGuide(**kwargs)


def test_energy_dims_must_match_layout():
    with pytest.raises(ValueError, match="do not match the layout"):
        DynamicsEnergy(ForwardDynamicsVAE(5, 2), LAYOUT)


def test_guidance_loss_parts_closed_form():
    from tensordict import TensorDict

    from torchrl_dadp.objectives import DADPGuidanceLoss

    fwd, inv = _energies()
    J = ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4))
    guide = DADPGuide(
        return_predictor=J,
        forward_energy=fwd,
        inverse_energy=inv,
        lam=0.8,
        beta_forward=0.3,
        beta_inverse=0.2,
    )
    loss = DADPGuidanceLoss(guide, LAYOUT)
    x = torch.randn(5, 8, 6)
    obs, act = LAYOUT.unpack(x)
    out = loss(TensorDict({"observation": obs, "action": act}, [5, 8]))
    with torch.no_grad():
        ef, ei, j = fwd(x), inv(x), J(x, torch.zeros(5, dtype=torch.long))
    torch.testing.assert_close(out["loss_dynamics"], 0.3 * ef.mean() + 0.2 * ei.mean())
    torch.testing.assert_close(out["loss_return"], -0.8 * j.mean())
    torch.testing.assert_close(out["objective"], (0.8 * j - 0.3 * ef - 0.2 * ei).mean())
    torch.testing.assert_close(out["energy_forward_per_step"].sum(-1), ef)
    # minimising the loss ascends the guidance objective: its gradient is -g
    mu = x.clone().requires_grad_(True)
    o, a = LAYOUT.unpack(mu)
    td = TensorDict({"observation": o, "action": a}, [5, 8])
    (loss(td)["loss_dynamics"] + loss(td)["loss_return"]).backward()
    torch.testing.assert_close(
        mu.grad * 5, -guide.gradient(x, torch.ones(5, dtype=torch.long)), rtol=1e-4, atol=1e-5
    )


def test_make_guide_variants():
    from torchrl_dadp.modules import make_guide

    fwd, inv = _energies()
    J = ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4))
    common = dict(return_predictor=J, forward_energy=fwd, inverse_energy=inv, lam=0.9, beta=0.1)
    g, pre = make_guide("diffuser", **common)
    assert pre is None and (g.lam, g.beta_forward, g.beta_inverse) == (0.9, 0.0, 0.0)
    g, _ = make_guide("dadp-f", **common)
    assert (g.beta_forward, g.beta_inverse) == (0.1, 0.0) and g.inverse_energy is None
    g, _ = make_guide("dadp-i", **common)
    assert (g.beta_forward, g.beta_inverse) == (0.0, 0.1)
    g, _ = make_guide("dadp-fi", **common, beta_forward=0.5)
    assert (g.beta_forward, g.beta_inverse) == (0.5, 0.1)
    g, _ = make_guide("dadp-f", forward_energy=fwd, beta=0.2)  # no J: λ is 0 (Maze2D)
    assert g.lam == 0.0
    with pytest.raises(ValueError, match="unknown variant 'dadp-x'"):
        make_guide("dadp-x", **common)


def test_diffuser_value_guide_step():
    from torchrl_dadp.modules import DiffuserValueGuide, DiffusionProcess

    J = ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4))
    process = DiffusionProcess(num_steps=10)
    guide = DiffuserValueGuide(J, process, scale=0.5, n_guide_steps=1, t_stopgrad=2)
    x = torch.randn(2, 8, 6)
    t = torch.tensor([5, 1])
    out = guide(x, t)
    xg = x.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(J(xg, t).sum(), xg)
    torch.testing.assert_close(out[0], x[0] + 0.5 * process.posterior_variance[5] * grad[0])
    assert torch.equal(out[1], x[1])  # t < t_stopgrad: no guidance


def test_sampling_reports_non_finite_guidance_once_per_chain():
    """Inside sample_loop the guide counts skipped rows on the device and warns once, at the end."""
    import warnings

    from torchrl_dadp.modules import sample_loop

    class NaNAtRow0(torch.nn.Module):
        kind = "forward"

        def forward(self, x):
            scale = torch.ones(x.shape[0])
            scale[0] = float("nan")  # only row 0's gradient is NaN
            return x.square().sum((-1, -2)) * scale

    model = _model(num_steps=6)
    guide = DADPGuide(forward_energy=NaNAtRow0(), beta_forward=0.5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with torch.no_grad():
            out = sample_loop(model, model.sampler(), (3, 8, 6), guide=guide)
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert messages == [
        "DADP guidance: non-finite gradient for 6 trajectories; their guidance is skipped"
    ]
    assert guide.skipped == 6 and torch.isfinite(out.trajectory).all()
    assert not guide._deferred and guide._pending is None


@pytest.mark.slow
def test_compiled_guide_gradient_equals_eager():
    """compile=True: g from torch.compile(torch.func.grad(objective)) equals autograd's."""
    fwd, inv = _energies()
    torch.manual_seed(2)
    J = ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4))
    kwargs = dict(
        return_predictor=J,
        forward_energy=fwd,
        inverse_energy=inv,
        lam=0.7,
        beta_forward=0.3,
        beta_inverse=0.2,
    )
    eager, compiled = DADPGuide(**kwargs), DADPGuide(**kwargs, compile=True)
    mu, t = torch.randn(3, 8, 6), torch.tensor([4, 4, 4])
    want = eager.gradient(mu, t)
    got = compiled.gradient(mu, t)
    assert torch.allclose(got, want, atol=1e-5, rtol=1e-4) and want.abs().max() > 1e-3
    with pytest.raises(ValueError, match="compile must be"):
        DADPGuide(**kwargs, compile="yes")


@pytest.mark.parametrize("kind", ["forward", "inverse"])
def test_energy_in_another_dtype_follows_the_vae(kind):
    """DynamicsEnergy(dtype=...): the VAE's MLPs on a copy in that dtype; values and gradients agree."""
    fwd, inv = _energies()
    base = fwd if kind == "forward" else inv
    hi = DynamicsEnergy(base.vae, LAYOUT, dtype=torch.float64)
    lo = DynamicsEnergy(base.vae, LAYOUT, dtype=torch.bfloat16)
    x = torch.randn(4, 8, 6, requires_grad=True)
    want, got_hi, got_lo = base(x), hi(x), lo(x)
    assert got_hi.dtype == got_lo.dtype == torch.float32
    assert torch.allclose(got_hi, want, rtol=1e-5, atol=1e-5)
    assert ((got_lo - want).abs() / want.abs()).max() < 2e-2
    (g,) = torch.autograd.grad(want.sum(), x)
    (g_hi,) = torch.autograd.grad(got_hi.sum(), x)
    (g_lo,) = torch.autograd.grad(got_lo.sum(), x)
    assert torch.allclose(g_hi, g, rtol=1e-4, atol=1e-5)
    assert torch.nn.functional.cosine_similarity(g_lo.flatten(), g.flatten(), dim=0) > 0.99
    # the copy follows the VAE's weights (an optimizer step changes them in place)
    opt = torch.optim.SGD(base.vae.parameters(), lr=0.5)
    base(x.detach()).sum().backward()
    opt.step()
    assert not torch.allclose(base(x), want, rtol=1e-3)
    assert torch.allclose(hi(x), base(x), rtol=1e-5, atol=1e-5)
    assert list(hi.state_dict()) == list(base.state_dict())  # the copy is not a submodule
    with pytest.raises(ValueError, match="dtype"):
        DynamicsEnergy(base.vae, LAYOUT, dtype=torch.int32)


def test_diffuser_value_guide_runs_before_each_denoiser_call_in_sample_loop():
    """``pre_guide`` in the chain: at every step the denoiser sees ``project(τ^i + n·scale·Σ^i·∇J)``
    (zero below ``t_stopgrad``), where τ^i is the chain's sample, and the guided input is what the
    step continues from. A linear J has the constant gradient ``w``, so the shift is in closed form."""
    from torchrl_dadp.modules import DiffuserValueGuide, sample_loop

    model = _model(num_steps=6)
    w = torch.randn(6)

    class LinearJ(torch.nn.Module):
        def forward(self, x, t):
            return (x * w).sum((-2, -1))

    pre = DiffuserValueGuide(LinearJ(), model.process, scale=0.3, n_guide_steps=2, t_stopgrad=2)
    s0 = torch.randn(2, 4)
    cond = LAYOUT.inpainting(8, observation=s0)
    seen = []

    def denoiser(x, t):
        seen.append((x.clone(), int(t[0])))
        return model.denoiser(x, t)

    with torch.no_grad():
        out = sample_loop(
            denoiser,
            model.sampler(),
            (2, 8, 6),
            conditioning=cond,
            pre_guide=pre,
            generator=torch.Generator().manual_seed(0),
            return_chain=True,
        )
        plain = sample_loop(
            model.denoiser,
            model.sampler(),
            (2, 8, 6),
            conditioning=cond,
            generator=torch.Generator().manual_seed(0),
        )
    assert [i for _, i in seen] == [5, 4, 3, 2, 1, 0]
    var = model.process.posterior_variance
    for (x_in, i), before in zip(seen, out.chain[:-1]):
        shift = 2 * 0.3 * var[i] * w if i >= 2 else torch.zeros(6)
        torch.testing.assert_close(x_in, cond.apply(before + shift))
    assert not torch.allclose(out.trajectory, plain.trajectory)  # the guided chain went elsewhere
    torch.testing.assert_close(LAYOUT.unpack(out.trajectory)[0][:, 0], s0)  # s_0 still imposed


def test_variance_weights_are_the_normalized_inverse_predictive_variance():
    """γ_t = (1 / mean_j Var_t,j) / mean_t(1 / mean_j Var_t,j); E = Σ_t γ_t e_t, and γ is not
    differentiated (∇E = Σ_t γ_t ∇e_t)."""
    fwd, _ = _energies()
    weighted = DynamicsEnergy(fwd.vae, LAYOUT, weighting="variance")
    x = torch.randn(3, 8, 6)
    obs, act = LAYOUT.unpack(x)
    inputs, _ = fwd.vae.inputs_targets(obs[:, :-1], act[:, :-1], obs[:, 1:])
    inv = 1.0 / fwd.vae.decoded_variance(inputs).mean(-1)
    gamma = inv / inv.mean(-1, keepdim=True)
    assert gamma.std() > 1e-3  # the VAE's variance differs between steps: a real weighting
    torch.testing.assert_close(weighted.weights(x), gamma)
    torch.testing.assert_close(weighted(x), (gamma * fwd.per_step(x)).sum(-1))
    xg = x.clone().requires_grad_(True)
    (got,) = torch.autograd.grad(weighted(xg).sum(), xg)
    xg2 = x.clone().requires_grad_(True)
    (want,) = torch.autograd.grad((gamma.detach() * fwd.per_step(xg2)).sum(), xg2)
    torch.testing.assert_close(got, want)


def test_a_huge_finite_guided_step_is_bounded():
    """With ``max_shift``, αΣ^i g is bounded entry-wise (normalized units): a finite but huge
    gradient moves the mean by at most the bound, and within the bound nothing changes. The
    default (``None``) is the paper's unbounded step."""
    fwd, _ = _energies()
    mu = torch.randn(2, 8, 6)
    t = torch.tensor([3, 3])
    variance = torch.full((2, 1, 1), 0.1)
    huge = DADPGuide(forward_energy=fwd, beta_forward=1e12, max_shift=10.0)
    free = DADPGuide(forward_energy=fwd, beta_forward=1e12)
    assert free.max_shift is None
    bounded = huge(mu, variance, t)
    unbounded = free(mu, variance, t)
    assert torch.isfinite(bounded).all()
    assert (bounded - mu).abs().max() <= 10.0 + 1e-4
    assert (unbounded - mu).abs().max() > 1e6  # what the bound prevents
    torch.testing.assert_close(bounded - mu, (unbounded - mu).clamp(-10.0, 10.0))
    small = DADPGuide(forward_energy=fwd, beta_forward=0.1, max_shift=10.0)
    torch.testing.assert_close(
        small(mu, variance, t),
        DADPGuide(forward_energy=fwd, beta_forward=0.1)(mu, variance, t),
        rtol=0,
        atol=0,
    )
    with pytest.raises(ValueError, match="max_shift must be a positive finite number"):
        DADPGuide(forward_energy=fwd, beta_forward=0.1, max_shift=0.0)
