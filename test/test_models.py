"""Networks, diffusion process, losses, EMA, checkpoints and the VAE world model."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from torchrl_dadp.checkpoints import (
    CheckpointError,
    load_diffusion_checkpoint,
    load_dynamics_checkpoint,
    load_return_checkpoint,
    save_diffusion_checkpoint,
    save_dynamics_checkpoint,
    save_return_checkpoint,
)
from torchrl_dadp.data import GaussianNormalizer
from torchrl_dadp.modules import (
    DDIMSampler,
    DDPMSampler,
    DiffusionProcess,
    ForwardDynamicsVAE,
    InverseDynamicsVAE,
    ReturnPredictor,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    sample_loop,
)
from torchrl_dadp.normalization import Normalization
from torchrl_dadp.objectives import DiffusionLoss, DynamicsVAELoss, ReturnLoss, dynamics_test_mse


def _tiny_model(num_steps=8, prediction_type="epsilon", obs_dim=4, act_dim=2):
    layout = TransitionLayout(obs_dim, act_dim)
    net = TemporalUnet(layout.transition_dim, dim=8, dim_mults=(1, 2))
    return TrajectoryDiffusion(net, layout, num_steps=num_steps, prediction_type=prediction_type)


def _windows(b=16, h=8, obs_dim=4, act_dim=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, h, obs_dim, generator=g).cumsum(1) * 0.3
    return TensorDict(
        {
            "observation": obs,
            "action": torch.randn(b, h, act_dim, generator=g),
            "return_to_go": torch.randn(b, h, 1, generator=g) * 3 + 5,
            ("next", "observation"): torch.cat([obs[:, 1:], obs[:, -1:]], 1),
        },
        [b, h],
    )


class TestTemporalUnet:
    def test_hopper_parameter_count(self):
        assert sum(p.numel() for p in TemporalUnet(14).parameters()) == 3_956_302

    @pytest.mark.parametrize("batch", [(), (4,), (2, 3)])
    def test_batch_shapes(self, batch):
        net = TemporalUnet(6, dim=8, dim_mults=(1, 2, 4))
        x = torch.randn(*batch, 16, 6)
        t = torch.zeros(batch, dtype=torch.long)
        assert net(x, t).shape == x.shape
        J = ReturnPredictor(6, 16, dim=8, dim_mults=(1, 4))
        assert J(x, t).shape == batch

    def test_horizon_must_divide(self):
        net = TemporalUnet(6, dim=8, dim_mults=(1, 2, 4, 8))
        with pytest.raises(
            ValueError, match=r"horizon 20 is not divisible by 2 \*\* \(len\(dim_mults\) - 1\) = 8"
        ):
            net(torch.randn(2, 20, 6), torch.zeros(2, dtype=torch.long))

    def test_wrong_transition_dim(self):
        with pytest.raises(ValueError, match=r"\[\*batch, horizon, 6\]"):
            TemporalUnet(6, dim=8, dim_mults=(1, 2))(
                torch.randn(2, 8, 5), torch.zeros(2, dtype=torch.long)
            )

    def test_time_embedding_matters(self):
        net = TemporalUnet(6, dim=8, dim_mults=(1, 2))
        x = torch.randn(2, 8, 6)
        assert not torch.allclose(net(x, torch.tensor([0, 0])), net(x, torch.tensor([5, 5])))


class TestDiffusionProcess:
    def test_schedule_and_posterior_closed_form(self):
        n, s = 20, 0.008
        p = DiffusionProcess(num_steps=n)
        x = np.linspace(0, n, n + 1)
        abar = np.cos(((x / n) + s) / (1 + s) * np.pi / 2) ** 2
        abar = abar / abar[0]
        betas = np.clip(1 - abar[1:] / abar[:-1], 0, 0.999)
        ac = np.cumprod(1 - betas)
        ac_prev = np.r_[1.0, ac[:-1]]
        post_var = betas * (1 - ac_prev) / (1 - ac)
        for name, want in {
            "betas": betas,
            "alphas_cumprod": ac,
            "posterior_variance": post_var,
            "posterior_log_variance_clipped": np.log(np.maximum(post_var, 1e-20)),
            "posterior_mean_coef1": betas * np.sqrt(ac_prev) / (1 - ac),
            "posterior_mean_coef2": (1 - ac_prev) * np.sqrt(1 - betas) / (1 - ac),
        }.items():
            got = getattr(p, name)
            assert got.dtype == torch.float32
            np.testing.assert_allclose(got.numpy(), want, rtol=1e-5, atol=1e-7, err_msg=name)

    def test_q_sample_moments(self):
        p = DiffusionProcess(num_steps=10)
        torch.manual_seed(0)
        x0 = torch.full((200_000, 1, 1), 2.0)
        t = torch.full((200_000,), 6)
        xt = p.q_sample(x0, t, torch.randn_like(x0))
        ab = float(p.alphas_cumprod[6])
        assert xt.mean().item() == pytest.approx(math.sqrt(ab) * 2.0, abs=0.01)
        assert xt.var().item() == pytest.approx(1 - ab, rel=0.02)

    def test_posterior_is_the_true_posterior(self):
        # q(x_{t-1} | x_t, x0) ∝ q(x_t | x_{t-1}) q(x_{t-1} | x0): check the Gaussian product in closed form
        p = DiffusionProcess(num_steps=10)
        t = 4
        b, ab_prev = p.betas[t].double(), p.alphas_cumprod[t - 1].double()
        x0, xt = torch.tensor(0.7, dtype=torch.float64), torch.tensor(-0.3, dtype=torch.float64)
        prec = (1 - b) / b + 1 / (1 - ab_prev)
        mean = ((1 - b).sqrt() / b * xt + ab_prev.sqrt() / (1 - ab_prev) * x0) / prec
        got_mean, got_var, _ = p.q_posterior(
            x0.float().reshape(1, 1, 1), xt.float().reshape(1, 1, 1), torch.tensor([t])
        )
        assert got_mean.item() == pytest.approx(mean.item(), abs=1e-5)
        assert got_var.item() == pytest.approx((1 / prec).item(), rel=1e-4)

    @pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
    def test_ddpm_step_equals_posterior(self, prediction_type):
        p = DiffusionProcess(num_steps=10, prediction_type=prediction_type)
        x0 = torch.randn(3, 4, 2)
        noise = torch.randn_like(x0)
        t = torch.full((3,), 7)
        xt = p.q_sample(x0, t, noise)
        out = DDPMSampler(p).step(noise if prediction_type == "epsilon" else x0, xt, t, 6)
        torch.testing.assert_close(out.x0, x0, atol=1e-4, rtol=1e-4)
        # the posterior q(τ^{t-1} | τ^t, τ^0) in closed form from the betas (Ho et al. Eq. 7),
        # not through q_posterior, which the sampler itself calls
        b = p.betas.double()
        ab = torch.cumprod(1 - b, 0)
        bt, abt, ab_prev = b[7], ab[7], ab[6]
        mean = (ab_prev.sqrt() * bt / (1 - abt)) * x0.double() + (
            (1 - bt).sqrt() * (1 - ab_prev) / (1 - abt)
        ) * xt.double()
        torch.testing.assert_close(out.mean.double(), mean, atol=1e-4, rtol=1e-4)
        variance = (bt * (1 - ab_prev) / (1 - abt)).expand_as(out.variance)
        torch.testing.assert_close(out.variance.double(), variance, atol=1e-7, rtol=1e-5)

    @pytest.mark.parametrize("prediction_type", ["epsilon", "sample"])
    def test_clip_denoised_clamps_the_predicted_start_in_every_step(self, prediction_type):
        """``clip_denoised``: τ̂^0 is clamped to ±clip_range before the posterior mean (Diffuser's
        Maze2D setting), at every step of the chain; entries inside the range are left as they are."""
        kw = dict(num_steps=10, prediction_type=prediction_type, clip_range=0.5)
        clipped, free = DiffusionProcess(clip_denoised=True, **kw), DiffusionProcess(**kw)
        x0 = torch.linspace(-2, 2, 24).reshape(3, 4, 2)  # half of it outside ±0.5
        noise = torch.randn_like(x0)
        t = torch.full((3,), 7)
        xt = free.q_sample(x0, t, noise)
        output = noise if prediction_type == "epsilon" else x0
        torch.testing.assert_close(free.predict_start(xt, t, output), x0, atol=1e-4, rtol=1e-4)
        torch.testing.assert_close(
            clipped.predict_start(xt, t, output), x0.clamp(-0.5, 0.5), atol=1e-4, rtol=1e-4
        )
        out = DDPMSampler(clipped).step(output, xt, t, 6)
        mean, _, _ = clipped.q_posterior(x0.clamp(-0.5, 0.5), xt, t)
        torch.testing.assert_close(out.mean, mean, atol=1e-4, rtol=1e-4)
        ddim = DDIMSampler(clipped, num_steps=5, eta=0.0).step(output, xt, t, 5)
        torch.testing.assert_close(ddim.x0, x0.clamp(-0.5, 0.5), atol=1e-4, rtol=1e-4)
        # a chain whose network always predicts τ^0 = 3 ends at the clip bound, not at 3
        if prediction_type == "sample":
            from torchrl_dadp.modules import sample_loop

            final = sample_loop(
                lambda x, t: torch.full_like(x, 3.0), DDPMSampler(clipped), (2, 4, 2)
            )
            torch.testing.assert_close(final.trajectory, torch.full((2, 4, 2), 0.5))
            final = sample_loop(lambda x, t: torch.full_like(x, 3.0), DDPMSampler(free), (2, 4, 2))
            torch.testing.assert_close(final.trajectory, torch.full((2, 4, 2), 3.0))

    def test_top_step_gain_of_a_prediction_error(self):
        # Why locomotion (N = 20, cosine, no clipping) predicts τ^0 as Diffuser does: at the first
        # reverse step (i = 19, β clipped to 0.999) an error δ in a predicted ε moves the mean by
        # −β / (√α · √(1 − ᾱ)) δ ≈ −31.6 δ, the same error in a predicted τ^0 by √ᾱ_18 β / (1 − ᾱ) δ ≈ 0.078 δ.
        # seeded, and in float64 (the step is linear in the output: the finite difference is exact
        # up to rounding), so the check does not depend on the RNG state or float32 cancellation
        g = torch.Generator().manual_seed(0)
        xt = torch.randn(2, 8, 3, generator=g, dtype=torch.float64)
        delta = 1e-2 * torch.randn(2, 8, 3, generator=g, dtype=torch.float64)
        t = torch.full((2,), 19)
        gains = {}
        for kind in ("epsilon", "sample"):
            p = DiffusionProcess(num_steps=20, prediction_type=kind)
            out = torch.randn(xt.shape, generator=g, dtype=torch.float64)
            moved = DDPMSampler(p).step(out + delta, xt, t, 18).mean
            gains[kind] = (moved - DDPMSampler(p).step(out, xt, t, 18).mean) / delta
        b, ab, ab_prev = 0.999, float(p.alphas_cumprod[19]), float(p.alphas_cumprod[18])
        eps_gain = b / (math.sqrt(1 - b) * math.sqrt(1 - ab))
        x0_gain = math.sqrt(ab_prev) * b / (1 - ab)
        assert eps_gain == pytest.approx(31.6, abs=0.05) and x0_gain == pytest.approx(
            0.078, abs=1e-3
        )
        # the buffers are float32: their rounding (and the β clip's) is the only slack left
        torch.testing.assert_close(
            gains["epsilon"], torch.full_like(xt, -eps_gain), rtol=1e-4, atol=0
        )
        torch.testing.assert_close(gains["sample"], torch.full_like(xt, x0_gain), rtol=1e-4, atol=0)

    def test_ddim_subsequence(self):
        # the DDIM step itself (mean, η, variance) is checked against the closed form in
        # test_sampling_gaussian_data_matches_the_closed_form
        model = _tiny_model(num_steps=20)
        sampler = DDIMSampler(model.process, num_steps=5)
        assert sampler.steps() == [(19, 14), (14, 10), (10, 5), (5, 0), (0, -1)]
        with pytest.raises(ValueError, match="DDIM num_steps must be in"):
            DDIMSampler(model.process, num_steps=50)

    @pytest.mark.parametrize("sampler,steps", [("ddpm", None), ("ddim", 4)])
    def test_inpainting_exact_after_every_step(self, sampler, steps):
        model = _tiny_model()
        s0, goal = torch.randn(3, 4), torch.randn(3, 2)
        out = model.sample(
            horizon=8,
            observation=s0,
            goal=goal,
            sampler=sampler,
            num_sample_steps=steps,
            return_chain=True,
        )
        obs_slice = model.layout.observation_slice
        for x in out.chain:
            assert torch.equal(x[:, 0, obs_slice], s0)
            assert torch.equal(x[:, -1, obs_slice.start : obs_slice.start + 2], goal)

    @pytest.mark.parametrize(
        "sampler,steps,eta",
        [("ddpm", None, 0.0), ("ddim", 7, 0.0), ("ddim", 7, 0.5), ("ddim", 20, 1.0)],
    )
    def test_sampling_gaussian_data_matches_the_closed_form(self, sampler, steps, eta):
        """For N(m, s²) data the exact τ^0 predictor is linear in τ^i, so each reverse step is a linear
        Gaussian map and the law of the sample follows in closed form (written here from the schedule,
        in float64): mean and variance of 20k samples must match it. A wrong posterior coefficient,
        variance, DDIM jump or η would move them (the variance by far more than the tolerance)."""
        p = DiffusionProcess(num_steps=20, prediction_type="sample")
        m, s2 = torch.tensor([1.0, -2.0]), 0.3**2
        ab_all = torch.cumprod(1 - p.betas.double(), 0)

        def denoiser(x, t):  # E[τ^0 | τ^i] under N(m, s²)
            ab = ab_all[t].to(x.dtype).view(-1, *([1] * (x.dim() - 1)))
            k = ab.sqrt() * s2 / (ab * s2 + 1 - ab)
            return m + k * (x - ab.sqrt() * m)

        kind = DDPMSampler(p) if sampler == "ddpm" else DDIMSampler(p, num_steps=steps, eta=eta)
        out = sample_loop(
            denoiser, kind, (20_000, 1, 2), generator=torch.Generator().manual_seed(0)
        )
        # closed form: x ~ N(mu, v) per dimension, from N(0, 1) at the first step
        mu, v = torch.zeros(2, dtype=torch.float64), 1.0
        md = m.double()
        for t, t_prev in kind.steps():
            ab = ab_all[t]
            k = ab.sqrt() * s2 / (ab * s2 + 1 - ab)
            a0 = md - k * ab.sqrt() * md  # x̂0 = a0 + k x
            if sampler == "ddpm":
                beta, ab_prev = (
                    1 - ab / (ab_all[t - 1] if t > 0 else 1.0),
                    (ab_all[t - 1] if t > 0 else 1.0),
                )
                c1 = beta * math.sqrt(ab_prev) / (1 - ab)
                c2 = (1 - ab_prev) * math.sqrt(1 - beta) / (1 - ab)
                var = beta * (1 - ab_prev) / (1 - ab) if t_prev >= 0 else 0.0
                A, B = c1 * k + c2, c1 * a0
            else:
                ab_prev = ab_all[t_prev] if t_prev >= 0 else torch.tensor(1.0, dtype=torch.float64)
                var = eta**2 * (1 - ab_prev) / (1 - ab) * (1 - ab / ab_prev)
                c_eps = (1 - ab_prev - var).clamp_min(0).sqrt()
                # ε̂ = (x − √ab x̂0) / √(1 − ab)
                e_x, e_0 = (1 - ab.sqrt() * k) / (1 - ab).sqrt(), -ab.sqrt() * a0 / (1 - ab).sqrt()
                A = ab_prev.sqrt() * k + c_eps * e_x
                B = ab_prev.sqrt() * a0 + c_eps * e_0
            mu, v = A * mu + B, A**2 * v + float(var)
        x = out.trajectory.reshape(-1, 2).double()
        n = x.shape[0]
        torch.testing.assert_close(x.mean(0), mu, atol=5 * math.sqrt(float(v) / n) + 1e-4, rtol=0)
        torch.testing.assert_close(
            x.var(0),
            torch.full((2,), float(v), dtype=torch.float64),
            rtol=5 * math.sqrt(2 / n) + 1e-3,
            atol=1e-7,
        )
        assert float(v) > 1e-3  # the test sees a real spread, not a point mass


def _overfit(loss, batch, steps=150, lr=3e-3, key=None):
    torch.manual_seed(0)
    opt = torch.optim.Adam(loss.parameters(), lr=lr)
    keys = key or [k for k in loss.out_keys if k.startswith("loss_")]

    def total():
        out = loss(batch)
        return sum(out[k] for k in keys)

    with torch.no_grad():
        first = float(sum(torch.stack([total() for _ in range(8)])) / 8)
    for _ in range(steps):
        value = total()
        opt.zero_grad()
        value.backward()
        opt.step()
    with torch.no_grad():
        last = float(sum(torch.stack([total() for _ in range(8)])) / 8)
    return first, last


class TestLosses:
    @pytest.mark.parametrize("prediction_type,ratio", [("epsilon", 0.7), ("sample", 0.6)])
    def test_diffusion_loss_overfits(self, prediction_type, ratio):
        # ε-prediction keeps a floor (fresh noise every call), so its bar is lower
        torch.manual_seed(0)  # the initial weights, whatever ran before
        loss = DiffusionLoss(_tiny_model(prediction_type=prediction_type), action_weight=10.0)
        first, last = _overfit(loss, _windows(), steps=300, key=["loss_diffusion"])
        assert last < ratio * first

    def test_diffusion_loss_weights_and_mask(self):
        model = _tiny_model(prediction_type="sample")
        loss = DiffusionLoss(model, action_weight=10.0, condition_on_goal=True)
        w = loss.loss_weights(8)
        act, obs = model.layout.action_slice, model.layout.observation_slice
        assert (
            torch.all(w[0, act] == 10.0)
            and torch.all(w[0, obs] == 0)
            and torch.all(w[-1, obs] == 0)
        )
        assert torch.all(w[1:-1] == 1.0)
        batch = _windows()
        batch["collector", "mask"] = torch.zeros(16, 8, dtype=torch.bool)
        assert loss(batch)["loss_diffusion"].item() == 0.0  # nothing valid, nothing learned

    def test_ema_with_soft_update(self):
        loss = DiffusionLoss(_tiny_model())
        updater = SoftUpdate(loss, eps=0.9)
        live = loss.diffusion_model_params.clone().detach()
        target_before = loss.target_diffusion_model_params.clone().detach()
        opt = torch.optim.SGD(loss.parameters(), lr=0.1)
        loss(_windows())["loss_diffusion"].backward()
        opt.step()
        updater.step()
        new_live = loss.diffusion_model_params.detach()
        expected = target_before * 0.9 + new_live * 0.1
        torch.testing.assert_close(loss.target_diffusion_model_params.detach(), expected)
        assert not torch.allclose(
            new_live["denoiser", "final_conv", "1", "weight"],
            live["denoiser", "final_conv", "1", "weight"],
        )

    def test_return_loss_overfits(self):
        torch.manual_seed(0)  # the initial weights, whatever ran before
        layout = TransitionLayout(4, 2)
        loss = ReturnLoss(
            ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4)),
            DiffusionProcess(num_steps=8),
            layout,
            target_loc=5.0,
            target_scale=3.0,
        )
        first, last = _overfit(loss, _windows(), steps=800)
        assert last < 0.5 * first
        assert ReturnLoss.fit_target(torch.tensor([1.0, 3.0])) == (2.0, 1.0)

    @pytest.mark.parametrize("cls", [ForwardDynamicsVAE, InverseDynamicsVAE])
    def test_vae_loss_overfits(self, cls):
        torch.manual_seed(0)
        obs = torch.randn(64, 4)
        act = torch.randn(64, 2)
        batch = TensorDict(
            {
                "observation": obs,
                "action": act,
                ("next", "observation"): obs + 0.1 * act.sum(-1, keepdim=True),
            },
            [64],
        )
        loss = DynamicsVAELoss(cls(4, 2, hidden_dim=64, latent_dim=8), kl_weight=0.1)
        first, last = _overfit(loss, batch, steps=300)
        assert last < first - 1.0
        out = loss(batch)
        assert out["mse"] < 0.5 * float(
            batch["next", "observation"].var() if cls is ForwardDynamicsVAE else act.var()
        )

    def test_vae_kl_and_nll_closed_form(self):
        z_mean, z_log_std = torch.tensor([[0.5, -1.0]]), torch.tensor([[0.0, math.log(2.0)]])
        kl = ForwardDynamicsVAE.kl_to_prior(z_mean, z_log_std)
        want = 0.5 * (0.25 + 1 - 1 - 0) + 0.5 * (1.0 + 4.0 - 1 - 2 * math.log(2.0))
        assert kl.item() == pytest.approx(want, rel=1e-6)
        nll = ForwardDynamicsVAE.gaussian_nll(
            torch.tensor([[1.0]]), torch.tensor([[0.0]]), torch.tensor([[0.0]])
        )
        assert nll.item() == pytest.approx(0.5 + 0.5 * math.log(2 * math.pi), rel=1e-6)

    def test_set_keys_custom_and_nested(self):
        loss = DiffusionLoss(_tiny_model())
        loss.set_keys(observation=("window", "obs"), action=("window", "act"))
        loss.loss_mask_key = "valid"  # TorchRL's masking
        batch = _windows()
        td = TensorDict(
            {
                ("window", "obs"): batch["observation"],
                ("window", "act"): batch["action"],
                "valid": torch.ones(16, 8, dtype=torch.bool),
            },
            [16, 8],
        )
        assert torch.isfinite(loss(td)["loss_diffusion"])
        assert ("window", "obs") in loss.in_keys
        with pytest.raises(ValueError):
            loss.set_keys(not_a_key="x")
        vae_loss = DynamicsVAELoss(ForwardDynamicsVAE(4, 2))
        vae_loss.set_keys(next_observation=("future", "obs"))
        td = TensorDict(
            {
                "observation": torch.randn(5, 4),
                "action": torch.randn(5, 2),
                ("future", "obs"): torch.randn(5, 4),
            },
            [5],
        )
        assert torch.isfinite(vae_loss(td)["loss_mse"])

    def test_a_nan_on_a_masked_step_never_reaches_any_loss(self):
        """Every loss reduces through TorchRL's masking: a NaN at a padded step (mask False) leaves
        the loss and its gradient as with any finite value there."""
        from torchrl_dadp.modules import (
            DADPGuide,
            DiffusionProcess,
            DynamicsEnergy,
            ReturnPredictor,
            TransitionLayout,
        )
        from torchrl_dadp.objectives import DADPGuidanceLoss, ReturnLoss

        layout = TransitionLayout(4, 2)
        batch = _windows()
        batch["next", "observation"] = batch["observation"].roll(-1, 1)
        batch["return_to_go"] = torch.randn(16, 8, 1)
        mask = torch.ones(16, 8, dtype=torch.bool)
        mask[3, 5:] = False  # window 3 padded after step 4
        mask[7, :] = False  # window 7 all padding
        batch["collector", "mask"] = mask
        poisoned = batch.clone()
        for key in ("observation", "action", ("next", "observation"), "return_to_go"):
            poisoned[key][~mask] = float("nan")
        vae = ForwardDynamicsVAE(4, 2)
        losses = {
            "loss_diffusion": DiffusionLoss(_tiny_model()),
            "loss_mse": DynamicsVAELoss(vae),
            "loss_return": ReturnLoss(
                ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4)),
                DiffusionProcess(num_steps=5),
                layout,
            ),
            "loss_dynamics": DADPGuidanceLoss(
                DADPGuide(forward_energy=DynamicsEnergy(vae, layout), beta_forward=0.5), layout
            ),
        }
        for key, loss in losses.items():
            values = []
            for data in (batch, poisoned):
                torch.manual_seed(0)
                loss.zero_grad()
                value = loss(data.clone())[key]
                value.backward()
                grads = [p.grad.clone() for p in loss.parameters() if p.grad is not None]
                values.append((value.detach(), grads))
            (clean, clean_grads), (value, grads) = values
            assert torch.isfinite(value), key
            torch.testing.assert_close(value, clean, msg=key)
            assert grads and all(torch.isfinite(g).all() for g in grads), key
            for a, b in zip(clean_grads, grads):
                torch.testing.assert_close(a, b, msg=key)
        # and the mask changes the loss: without it the padded steps count
        loss = DiffusionLoss(_tiny_model())
        loss.loss_mask_key = None
        torch.manual_seed(0)
        assert not torch.isfinite(loss(poisoned.clone())["loss_diffusion"])

    def test_reduction_none(self):
        loss = DiffusionLoss(_tiny_model(), reduction="none")
        assert loss(_windows())["loss_diffusion"].shape == (16,)
        with pytest.raises(ValueError, match="reduction"):
            DiffusionLoss(_tiny_model(), reduction="max")

    def test_loss_state_dict_round_trip(self):
        a, b = DiffusionLoss(_tiny_model()), DiffusionLoss(_tiny_model())
        b.load_state_dict(a.state_dict())
        torch.manual_seed(3)
        la = a(_windows())["loss_diffusion"]
        torch.manual_seed(3)
        lb = b(_windows())["loss_diffusion"]
        assert torch.equal(la, lb)


class TestCheckpoints:
    def test_diffusion_round_trip_with_ema_and_normalizers(self, tmp_path):
        loss = DiffusionLoss(_tiny_model())
        SoftUpdate(loss, eps=0.5)
        with torch.no_grad():
            for p in loss.target_diffusion_model_params.values(True, True):
                p.add_(0.01)
        norm = GaussianNormalizer.fit(torch.randn(100, 4))
        path = save_diffusion_checkpoint(
            tmp_path / "diffusion.pt",
            loss.diffusion_model,
            ema_state=loss.ema_state_dict(),
            normalization={"observation": norm},
            extra={"step": 7},
        )
        model, norms, ckpt = load_diffusion_checkpoint(path, observation_dim=4, action_dim=2)
        assert ckpt["extra"]["step"] == 7
        torch.testing.assert_close(norms["observation"].loc, norm.loc)
        ema = loss.ema_state_dict()
        for k, v in model.state_dict().items():
            torch.testing.assert_close(v, ema[k])
        live, _, _ = load_diffusion_checkpoint(path, use_ema=False)
        x, t = torch.randn(2, 8, 6), torch.tensor([1, 2])
        with torch.no_grad():
            torch.testing.assert_close(live(x, t), loss.diffusion_model(x, t))
        assert sorted(p.name for p in tmp_path.iterdir()) == ["diffusion.pt"]  # no temporary left

    def test_mismatched_dims_and_components(self, tmp_path):
        path = save_diffusion_checkpoint(tmp_path / "d.pt", _tiny_model())
        with pytest.raises(CheckpointError, match="observation_dim=4, but 11 was expected"):
            load_diffusion_checkpoint(path, observation_dim=11)
        with pytest.raises(
            CheckpointError, match="holds a 'diffusion' checkpoint, expected 'dynamics'"
        ):
            load_dynamics_checkpoint(path)
        bad = tmp_path / "bad.pt"
        bad.write_bytes(b"\x00garbage")
        with pytest.raises(CheckpointError, match="not a readable checkpoint"):
            load_diffusion_checkpoint(bad)

    def test_return_and_dynamics_round_trip(self, tmp_path):
        J = ReturnPredictor(6, 8, dim=8, dim_mults=(1, 4))
        path = save_return_checkpoint(tmp_path / "J.pt", J, target_loc=1.5, target_scale=2.5)
        J2, target, _, _ = load_return_checkpoint(path, transition_dim=6, horizon=8)
        assert target == (1.5, 2.5)
        x, t = torch.randn(3, 8, 6), torch.zeros(3, dtype=torch.long)
        torch.testing.assert_close(J2(x, t), J(x, t))
        with pytest.raises(CheckpointError, match="horizon=8, but 16 was expected"):
            load_return_checkpoint(path, horizon=16)
        for cls in (ForwardDynamicsVAE, InverseDynamicsVAE):
            vae = cls(4, 2, hidden_dim=32, latent_dim=4)
            p = save_dynamics_checkpoint(tmp_path / f"{cls.kind}.pt", vae)
            vae2, _, _ = load_dynamics_checkpoint(p, kind=cls.kind, observation_dim=4, action_dim=2)
            s, a = torch.randn(5, 4), torch.randn(5, 2)
            other = a if cls is ForwardDynamicsVAE else torch.randn(5, 4)
            torch.testing.assert_close(vae2.predict(s, other), vae.predict(s, other))
            with pytest.raises(CheckpointError, match="action_dim=2, but 3 was expected"):
                load_dynamics_checkpoint(p, action_dim=3)
        with pytest.raises(CheckpointError, match="holds a forward dynamics VAE, expected inverse"):
            load_dynamics_checkpoint(tmp_path / "forward.pt", kind="inverse")


@pytest.fixture(scope="module")
def umaze_vaes(_umaze_20k_cache):
    """Forward and inverse VAEs trained briefly on generated U-Maze data, with a held-out split."""
    from torchrl_dadp.data import load_offline_dataset

    arrays, _ = _umaze_20k_cache  # the session's shared dataset (conftest), read only
    data = load_offline_dataset(arrays).transitions
    n = data.shape[0]
    train, test = data[: int(0.9 * n)], data[int(0.9 * n) :]
    obs_norm = GaussianNormalizer.fit(train["observation"])
    act_norm = GaussianNormalizer.fit(train["action"])
    norm_train = TensorDict(
        {
            "observation": obs_norm.normalize(train["observation"]),
            "action": act_norm.normalize(train["action"]),
            ("next", "observation"): obs_norm.normalize(train["next", "observation"]),
        },
        train.shape,
    )
    torch.manual_seed(0)
    vaes = {}
    for cls in (ForwardDynamicsVAE, InverseDynamicsVAE):
        vae = cls(4, 2)
        loss = DynamicsVAELoss(vae, kl_weight=0.05)
        opt = torch.optim.Adam(loss.parameters(), lr=1e-3)
        for _ in range(1500):
            idx = torch.randint(0, norm_train.shape[0], (256,))
            out = loss(norm_train[idx])
            total = out["loss_reconstruction"] + out["loss_kl"] + out["loss_mse"]
            opt.zero_grad()
            total.backward()
            opt.step()
        vaes[cls.kind] = vae
    return vaes, test, obs_norm, act_norm


class TestTrainedDynamics:
    def test_heldout_mse_beats_baselines(self, umaze_vaes):
        vaes, test, obs_norm, act_norm = umaze_vaes
        for kind, vae in vaes.items():
            report = dynamics_test_mse(
                vae,
                test["observation"],
                test["action"],
                test["next", "observation"],
                normalization=Normalization(observation=obs_norm, action=act_norm),
            )
            assert report["mse_raw"] < report["baseline_mse_raw"], (kind, report)
            assert report["mse_normalized"] < report["baseline_mse_normalized"], (kind, report)
        # the forward model is far better than copying the state (velocities change every step)
        fwd = dynamics_test_mse(
            vaes["forward"],
            test["observation"],
            test["action"],
            test["next", "observation"],
            normalization=Normalization(observation=obs_norm, action=act_norm),
        )
        assert fwd["mse_raw"] < 0.2 * fwd["baseline_mse_raw"]

    def test_mppi_through_the_learned_model(self, umaze_vaes):
        from torchrl.modules import MPPIPlanner

        from torchrl_dadp.envs import MAZES
        from torchrl_dadp.modules import (
            GoalReward,
            ReturnAdvantage,
            VAEWorldModelEnv,
            make_vae_world_model,
        )

        vaes, _, obs_norm, act_norm = umaze_vaes
        goal = torch.as_tensor(MAZES["umaze"].eval_goal, dtype=torch.float32)
        world = make_vae_world_model(
            vaes["forward"],
            GoalReward(goal, dense=True),
            normalization=Normalization(observation=obs_norm, action=act_norm),
        )
        env = VAEWorldModelEnv(world, 4, 2)
        imagined = env.rollout(
            10,
            tensordict=env.reset(TensorDict({"observation": torch.zeros(4)}, [])),
            auto_reset=False,
        )
        assert (
            imagined["next", "observation"].shape == (10, 4)
            and torch.isfinite(imagined["next", "reward"]).all()
        )
        torch.manual_seed(0)
        planner = MPPIPlanner(
            env,
            ReturnAdvantage(),
            temperature=1.0,
            planning_horizon=10,
            optim_steps=3,
            num_candidates=64,
            top_k=8,
        )
        start = goal + torch.tensor([0.6, 0.0])  # east of the goal, in the open top corridor
        with torch.no_grad():
            td = planner(TensorDict({"observation": torch.cat([start, torch.zeros(2)])}, []))
        from torchrl.modules import CEMPlanner

        cem = CEMPlanner(env, planning_horizon=10, optim_steps=3, num_candidates=64, top_k=8)
        with torch.no_grad():
            cem_action = cem(TensorDict({"observation": torch.cat([start, torch.zeros(2)])}, []))
        west = torch.tensor([-1.0, 0.0])  # towards the goal, 0.6 west in the open corridor
        for name, action in (("mppi", td["action"]), ("cem", cem_action["action"])):
            assert action.abs().max() <= 1.0, name
            cosine = torch.nn.functional.cosine_similarity(action, west, dim=0)
            assert cosine > 0.7, (name, action)  # heads towards the goal, not just west-ish

            # and in the model the planned action brings the point nearer than doing nothing
            # or than the opposite action, over the planning horizon
            def distance_after(a):
                state = torch.cat([start, torch.zeros(2)])
                rollout = env.rollout(
                    10,
                    policy=lambda observation, a=a: a.clone(),  # one action, held
                    tensordict=env.reset(TensorDict({"observation": state}, [])),
                    auto_reset=False,
                )
                return (rollout["next", "observation"][-1, :2] - goal).norm()

            with torch.no_grad():
                near = distance_after(action)
                assert near < distance_after(torch.zeros(2)), name
                assert near < distance_after(-action), name


# --- fast paths: Mish, cached step projections -------------------------------------------------


@pytest.mark.parametrize("numel", [100, 5000, 70_000])
def test_mish_matches_aten(numel):
    from torchrl_dadp.modules.models.temporal_unet import mish

    x = torch.linspace(-40.0, 40.0, numel, dtype=torch.float64)
    x = torch.cat([x, torch.tensor([0.0, -1e-8, 1e-8, 14.9, 15.1, -88.0, 88.0], dtype=x.dtype)])
    for dtype in (torch.float64, torch.float32):
        xd = x.to(dtype)
        want = torch.nn.functional.mish(x).to(dtype)
        with torch.no_grad():
            assert torch.allclose(mish(xd), want, atol=2e-6, rtol=1e-6)
        assert torch.equal(xd, x.to(dtype))  # the input is never written in place
        # with autograd: ATen's kernel, so gradients are ATen's
        xg = xd.clone().requires_grad_(True)
        (got,) = torch.autograd.grad(mish(xg).sum(), xg)
        (ref,) = torch.autograd.grad(torch.nn.functional.mish(xg).sum(), xg)
        assert torch.equal(got, ref)


def test_step_projection_cache_is_exact_and_follows_weight_updates():
    import copy

    torch.manual_seed(0)
    # float64: the cached projections are computed at batch 1, the others at batch 5
    net = TemporalUnet(6, dim=8, dim_mults=(1, 2)).double().eval()
    x, t = torch.randn(5, 8, 6, dtype=torch.float64), torch.full((5,), 3)
    uncached = net(x, t).detach()  # gradient mode: no cache
    with torch.no_grad():
        assert torch.allclose(net(x, t), uncached, atol=1e-12)
        assert list(net._projections._cache) == [3]
        mixed = torch.tensor([0, 1, 2, 3, 4])
        assert torch.allclose(net(x, mixed), net(x, mixed).clone(), atol=0)
        assert list(net._projections._cache) == [3]  # non-uniform steps are not cached
        clone = copy.deepcopy(net)
        assert torch.equal(clone(x, t), net(x, t))
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    net.train()
    loss = net(x, t).square().mean()
    loss.backward()
    opt.step()
    net.eval()
    with torch.no_grad():
        after = net(x, t)
    assert not torch.allclose(after, uncached, atol=1e-4)
    assert torch.allclose(after, _no_cache(net, x, t), atol=1e-12)
    net.load_state_dict(clone.state_dict())
    with torch.no_grad():
        assert torch.allclose(net(x, t), uncached, atol=1e-12)


def _no_cache(net, x, t):
    with torch.enable_grad():
        return net(x, t).detach()


def test_world_model_env_takes_its_specs_from_the_real_env():
    from torchrl_dadp.envs import make_maze2d_env
    from torchrl_dadp.modules import GoalReward, VAEWorldModelEnv, make_vae_world_model

    real = make_maze2d_env("umaze", seed=0)
    imagined = VAEWorldModelEnv(
        make_vae_world_model(ForwardDynamicsVAE(4, 2), GoalReward([0.0, 0.0])), env=real
    )
    assert imagined.action_spec == real.action_spec
    assert imagined.observation_spec["observation"] == real.observation_spec["observation"]
    td = imagined.reset(TensorDict({"observation": torch.ones(4)}, []))
    assert imagined.rollout(3, tensordict=td, auto_reset=False)["next", "observation"].shape == (
        3,
        4,
    )
    with pytest.raises(ValueError, match="env= .a real env. or observation_dim and action_dim"):
        VAEWorldModelEnv(make_vae_world_model(ForwardDynamicsVAE(4, 2), GoalReward([0.0, 0.0])))
    real.close()
