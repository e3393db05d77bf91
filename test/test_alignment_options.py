"""The alignment options beside Eq. 19 and the action rules: closed forms, exact values, errors."""

from __future__ import annotations

import pytest
import torch
from conftest import planner_spec_of
from torch import nn

from torchrl_dadp.data import GaussianNormalizer
from torchrl_dadp.envs import make_maze2d_env, with_policy_state
from torchrl_dadp.modules import (
    ConsistencyProjection,
    DADPGuide,
    DADPPlanner,
    DynamicsEnergy,
    FollowPath,
    ForwardDynamicsVAE,
    InverseDynamicsActions,
    InverseDynamicsVAE,
    ModelRollout,
    PlannerSpec,
    RolloutRanker,
    TemporalUnet,
    TrajectoryDiffusion,
    TransitionLayout,
    energy_curvature,
    make_planner,
    model_rollout,
    sample_loop,
    stable_max_variance,
)
from torchrl_dadp.modules.diffusion import (
    DDIMSampler,
    DDPMSampler,
    StepContext,
    final_step_variance,
)
from torchrl_dadp.normalization import Normalization

LAYOUT = TransitionLayout(2, 2)  # position-like states moved by their actions


class Quadratic(nn.Module):
    """E(x) = Σ (x − c)², a stand-in energy with Hessian 2·I (passes DADPGuide's kind check)."""

    kind = "forward"

    def __init__(self, center: float = 0.0):
        super().__init__()
        self.center = center

    def forward(self, x):
        return (x - self.center).pow(2).sum((-2, -1))


class Integrator(nn.Module):
    """Known dynamics: s' = s + a (forward) and a = s' − s (inverse), with the VAEs' interface."""

    observation_dim = action_dim = 2

    def __init__(self, kind):
        super().__init__()
        self.kind = kind

    def predict(self, s, other):
        return s + other if self.kind == "forward" else other - s


def _context(x0, *, final=False, final_variance=0.5, predict_x0=None):
    return StepContext(
        x=x0.clone(),
        x0=x0,
        final=final,
        final_variance=torch.full((x0.shape[0], 1, 1), final_variance),
        predict_x0=predict_x0 or (lambda v: v),
        project=lambda v: v,
    )


# ---------------------------------------------------------------- the guide's options


@pytest.mark.parametrize("n", [1, 3, 10])
def test_inner_steps_follow_the_closed_form(n):
    """g = −2β(μ − c): n steps of size αΣ give μ_n − c = (1 − 2αΣβ)^n (μ − c)."""
    guide = DADPGuide(forward_energy=Quadratic(1.0), beta_forward=0.5, alpha=2.0, n_guide_steps=n)
    mu = torch.randn(3, 5, 4)
    var = torch.full((3, 1, 1), 0.1)
    out = guide(mu, var, torch.full((3,), 4), context=_context(torch.randn(3, 5, 4)))
    torch.testing.assert_close(out - 1.0, (1 - 2 * 2.0 * 0.1 * 0.5) ** n * (mu - 1.0))


def test_paper_schedule_without_context_is_eq19():
    guide = DADPGuide(forward_energy=Quadratic(), beta_forward=0.25)
    mu, var = torch.randn(2, 5, 4), torch.full((2, 1, 1), 0.3)
    torch.testing.assert_close(guide(mu, var, torch.tensor([2, 2])), mu - 0.3 * 0.25 * 2 * mu)


def test_gated_schedule_acts_at_the_last_steps_only():
    guide = DADPGuide(forward_energy=Quadratic(), beta_forward=1.0, schedule="gated", gate_steps=3)
    mu, var = torch.randn(2, 5, 4), torch.full((2, 1, 1), 0.1)
    assert torch.equal(guide(mu, var, torch.tensor([3, 3])), mu)  # i = 3 is not among the last 3
    torch.testing.assert_close(guide(mu, var, torch.tensor([2, 2])), mu * (1 - 0.2))


def test_bounded_schedule_caps_the_variance():
    guide = DADPGuide(
        forward_energy=Quadratic(), beta_forward=1.0, schedule="bounded", max_variance=0.05
    )
    mu = torch.randn(2, 5, 4)
    # Σ = 0.8 would overshoot (1 − 2·0.8 < 0); capped at 0.05 the step contracts by 0.9
    torch.testing.assert_close(
        guide(mu, torch.full((2, 1, 1), 0.8), torch.tensor([9, 9])), 0.9 * mu
    )
    torch.testing.assert_close(
        guide(mu, torch.full((2, 1, 1), 0.01), torch.tensor([1, 1])), 0.98 * mu
    )


def test_x0_target_takes_the_gradient_at_the_clean_plan():
    guide = DADPGuide(forward_energy=Quadratic(), beta_forward=1.0, target="x0")
    mu, x0 = torch.randn(2, 5, 4), torch.randn(2, 5, 4)
    out = guide(mu, torch.full((2, 1, 1), 0.1), torch.tensor([3, 3]), context=_context(x0))
    torch.testing.assert_close(out, mu - 0.1 * 2 * x0)
    with pytest.raises(ValueError, match="context"):
        guide(mu, torch.full((2, 1, 1), 0.1), torch.tensor([3, 3]))


def test_x0_denoiser_target_differentiates_through_the_denoiser():
    """τ̂^0(x) = 3x: ∇_x E(3x) = 6·3x = 18x for E = Σ(·)²."""
    guide = DADPGuide(forward_energy=Quadratic(), beta_forward=1.0, target="x0-denoiser")
    mu, x = torch.randn(2, 5, 4), torch.randn(2, 5, 4)
    context = StepContext(
        x=x,
        x0=3 * x,
        final=False,
        final_variance=torch.zeros(2, 1, 1),
        predict_x0=lambda v: 3 * v,
        project=lambda v: v,
    )
    out = guide(mu, torch.full((2, 1, 1), 0.01), torch.tensor([3, 3]), context=context)
    torch.testing.assert_close(out, mu - 0.01 * 18 * x)


def test_final_step_is_guided_with_the_clipped_variance():
    mu = torch.randn(2, 5, 4)
    zero = DADPGuide(forward_energy=Quadratic(), beta_forward=1.0)
    clipped = DADPGuide(forward_energy=Quadratic(), beta_forward=1.0, final_step="clipped")
    no_var = torch.zeros(2, 1, 1)  # what DDPM gives the last step
    ctx = _context(torch.randn(2, 5, 4), final=True, final_variance=0.25)
    assert torch.equal(zero(mu, no_var, torch.tensor([0, 0]), context=ctx), mu)
    torch.testing.assert_close(clipped(mu, no_var, torch.tensor([0, 0]), context=ctx), 0.5 * mu)
    model = TrajectoryDiffusion(TemporalUnet(4, dim=8, dim_mults=(1, 2)), LAYOUT, num_steps=6)
    torch.testing.assert_close(
        final_step_variance(model.process, no_var),
        model.process.posterior_variance[1].expand(2, 1, 1),
    )
    assert float(model.process.posterior_variance[0]) == 0.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"schedule": "cosine"}, "schedule"),
        ({"schedule": "gated"}, "gate_steps"),
        ({"schedule": "bounded", "max_variance": 0.0}, "max_variance"),
        ({"target": "noise"}, "target"),
        ({"n_guide_steps": 0}, "n_guide_steps"),
        ({"final_step": "half"}, "final_step"),
        ({"target": "x0-denoiser", "compile": True}, "compile"),
    ],
)
def test_guide_options_are_checked(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DADPGuide(forward_energy=Quadratic(), beta_forward=1.0, **kwargs)


def test_curvature_and_the_stable_bound():
    x = torch.randn(3, 5, 4)
    torch.testing.assert_close(energy_curvature(Quadratic(), x), torch.full((3,), 2.0))
    assert stable_max_variance(Quadratic(), x, beta=0.5, alpha=2.0) == pytest.approx(0.5)
    # at that bound a guided step on E lands on its minimum: no overshoot
    guide = DADPGuide(
        forward_energy=Quadratic(),
        beta_forward=0.5,
        alpha=2.0,
        schedule="bounded",
        max_variance=0.5,
    )
    torch.testing.assert_close(
        guide(x, torch.ones(3, 1, 1), torch.tensor([5, 5, 5])), torch.zeros_like(x)
    )


# ---------------------------------------------------------------- the reverse loop's hooks


@pytest.mark.parametrize("sampler_kind", ["ddpm", "ddim"])
def test_step_from_x0_is_the_step(sampler_kind):
    model = TrajectoryDiffusion(TemporalUnet(4, dim=8, dim_mults=(1, 2)), LAYOUT, num_steps=6)
    sampler = (
        DDPMSampler(model.process)
        if sampler_kind == "ddpm"
        else DDIMSampler(model.process, num_steps=3)
    )
    x, t = torch.randn(2, 8, 4), torch.tensor([3, 3])
    out = sampler.step(torch.randn(2, 8, 4), x, t, 1)
    again = sampler.step_from_x0(out.x0, x, t, 1)
    torch.testing.assert_close(again.mean, out.mean)
    torch.testing.assert_close(again.variance, out.variance)


def test_x0_hook_decides_the_plan_and_refine_acts_last():
    """τ^0 prediction: the last step's mean is τ̂^0, so a hook returning c gives exactly c (s_0 kept)."""
    torch.manual_seed(0)
    model = TrajectoryDiffusion(
        TemporalUnet(4, dim=8, dim_mults=(1, 2)), LAYOUT, num_steps=5, prediction_type="sample"
    )
    s0 = torch.randn(3, 2)
    calls = []

    def hook(x0, t):
        calls.append(int(t[0]))
        return torch.full_like(x0, 0.5)

    out = model.sample(horizon=8, observation=s0, x0_hook=hook)
    assert calls == [4, 3, 2, 1, 0]
    obs, act = LAYOUT.unpack(out.trajectory)
    assert (
        torch.equal(obs[:, 0], s0) and bool((obs[:, 1:] == 0.5).all()) and bool((act == 0.5).all())
    )
    seen = []

    def refine(x, project):
        seen.append(x.clone())
        return project(x + 1.0)

    out = model.sample(horizon=8, observation=s0, x0_hook=hook, refine=refine)
    assert len(seen) == 1 and torch.equal(LAYOUT.unpack(out.trajectory)[0][:, 0], s0)
    assert bool((LAYOUT.unpack(out.trajectory)[1] == 1.5).all())


def test_sample_loop_passes_the_step_context():
    model = TrajectoryDiffusion(TemporalUnet(4, dim=8, dim_mults=(1, 2)), LAYOUT, num_steps=4)
    contexts = []

    class Recorder:
        uses_context = True

        def __call__(self, mean, variance, t, context):
            contexts.append((int(t[0]), context.final, float(context.final_variance.flatten()[0])))
            return mean

    sample_loop(model.denoiser, DDPMSampler(model.process), (2, 8, 4), guide=Recorder())
    pv1 = float(model.process.posterior_variance[1])
    assert contexts == [
        (3, False, pytest.approx(pv1)),
        (2, False, pytest.approx(pv1)),
        (1, False, pytest.approx(pv1)),
        (0, True, pytest.approx(pv1)),
    ]


# ---------------------------------------------------------------- feasibility objects


def test_model_rollout_is_consistent_under_the_forward_model():
    torch.manual_seed(0)
    fwd, inv = Integrator("forward"), Integrator("inverse")
    plans = torch.randn(3, 6, 4)
    rolled = model_rollout(fwd, LAYOUT, plans)
    obs, act = LAYOUT.unpack(rolled)
    torch.testing.assert_close(obs[:, 0], LAYOUT.unpack(plans)[0][:, 0])
    torch.testing.assert_close(obs[:, 1:], obs[:, :-1] + act[:, :-1])  # E^F = 0
    torch.testing.assert_close(act, LAYOUT.unpack(plans)[1])  # the plan's own actions
    # tracking: M_i's actions reach every planned state exactly under these dynamics
    tracked = model_rollout(fwd, LAYOUT, plans, inverse_vae=inv)
    torch.testing.assert_close(LAYOUT.unpack(tracked)[0], LAYOUT.unpack(plans)[0])
    # clamped actions: the states follow the clamped ones
    clamped = model_rollout(fwd, LAYOUT, plans, inverse_vae=inv, action_low=-0.1, action_high=0.1)
    o, a = LAYOUT.unpack(clamped)
    assert float(a[:, :-1].abs().max()) <= 0.1 + 1e-6
    torch.testing.assert_close(o[:, 1:], o[:, :-1] + a[:, :-1])


def test_model_rollout_hook_gates_and_mixes():
    real = ForwardDynamicsVAE(2, 2, hidden_dim=16, latent_dim=4)
    hook = ModelRollout(real, LAYOUT, steps=2, mix=0.5)
    x0 = torch.randn(2, 6, 4)
    assert torch.equal(hook(x0, torch.tensor([2, 2])), x0)
    with torch.no_grad():
        rolled = model_rollout(real, LAYOUT, x0)
    torch.testing.assert_close(hook(x0, torch.tensor([1, 1])), 0.5 * (x0 + rolled))
    with pytest.raises(ValueError, match="inverse_vae"):
        ModelRollout(real, LAYOUT, mode="track")
    with pytest.raises(ValueError, match="mix"):
        ModelRollout(real, LAYOUT, mix=0.0)
    with pytest.raises(ValueError, match="forward"):
        ModelRollout(InverseDynamicsVAE(2, 2), LAYOUT)


def test_projection_converges_to_the_proximal_point():
    """min Σ(x − c)² + ρ‖x − x_0‖² is x* = (c + ρ x_0) / (1 + ρ)."""
    x0 = torch.randn(2, 6, 4)
    refine = ConsistencyProjection(forward_energy=Quadratic(2.0), steps=200, lr=0.1, proximity=0.5)
    torch.testing.assert_close(refine(x0), (2.0 + 0.5 * x0) / 1.5)
    frozen = torch.tensor([True, False, False, False])
    held = ConsistencyProjection(forward_energy=Quadratic(2.0), steps=200, lr=0.1, frozen=frozen)
    out = held(x0, project=lambda v: torch.cat([v[:, :1] * 0, v[:, 1:]], 1))
    assert torch.equal(out[..., 0], torch.cat([x0[:, :1, 0] * 0, x0[:, 1:, 0]], 1))  # held entries
    torch.testing.assert_close(out[:, 1:, 1:], torch.full_like(out[:, 1:, 1:], 2.0))
    assert bool((out[:, 0] == 0).all())  # the constraint re-imposed
    with pytest.raises(ValueError, match="positive weight"):
        ConsistencyProjection(forward_energy=Quadratic(), beta_forward=0.0)


def test_projection_lowers_a_real_energy():
    torch.manual_seed(0)
    energy = DynamicsEnergy(ForwardDynamicsVAE(2, 2, hidden_dim=16, latent_dim=4), LAYOUT)
    x = torch.randn(4, 8, 4)
    kappa = float(energy_curvature(energy, x).max())
    out = ConsistencyProjection(forward_energy=energy, steps=30, lr=0.5 / kappa)(x)
    assert bool((energy(out) < 0.5 * energy(x)).all())


def test_rollout_ranker_prefers_the_plan_whose_actions_reach_the_goal():
    fwd = Integrator("forward")
    goal = torch.tensor([[1.0, 1.0]])
    good_obs = torch.linspace(0, 1, 5)[:, None].expand(5, 2)
    good = LAYOUT.pack(good_obs, torch.full((5, 2), 0.25))  # consistent, reaches the goal
    bad = LAYOUT.pack(good_obs, torch.full((5, 2), -0.25))  # the same states, actions going back
    plans = torch.stack([bad, good])[None]
    scores = RolloutRanker(fwd, LAYOUT)(plans, goal=goal, goal_dims=2)
    # bad: E^F = 4 steps × 2 entries × 0.5² = 2, rollout ends at −1: gap 2·2² = 8
    torch.testing.assert_close(scores, torch.tensor([[-10.0, 0.0]]))


# ---------------------------------------------------------------- the action rules


def test_inverse_rule_feeds_the_reached_state_and_the_planned_next_one():
    rule = InverseDynamicsActions(Integrator("inverse"), LAYOUT)
    plan = LAYOUT.pack(torch.arange(5.0)[None, :, None].expand(2, 5, 2), torch.zeros(2, 5, 2))
    obs = torch.tensor([[0.5, 0.5], [3.0, 3.0]])
    action, progress = rule(obs, plan, torch.tensor([0, 4]), torch.tensor([7, 7]))
    # row 0: planned s_1 = 1 from the reached 0.5; row 1: past the plan, its last state 4
    torch.testing.assert_close(action, torch.tensor([[0.5, 0.5], [1.0, 1.0]]))
    assert progress.tolist() == [7, 7]
    norm = GaussianNormalizer(torch.full((2,), 1.0), torch.full((2,), 2.0))
    scaled = InverseDynamicsActions(
        Integrator("inverse"), LAYOUT, normalization=Normalization(observation=norm, action=norm)
    )
    # normalized: (1 − 0.5) / 2 = 0.25, de-normalized as an action: 0.25·2 + 1 = 1.5
    torch.testing.assert_close(
        scaled(obs[:1], plan[:1], torch.tensor([0]), torch.tensor([0]))[0],
        torch.tensor([[1.5, 1.5]]),
    )
    with pytest.raises(ValueError, match="inverse"):
        InverseDynamicsActions(Integrator("forward"), LAYOUT)


def test_planner_executes_the_inverse_rule_in_pointmaze():
    torch.manual_seed(0)
    layout = TransitionLayout(4, 2)
    model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), layout, num_steps=3)
    inverse = InverseDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4)
    planner = DADPPlanner(
        model,
        horizon=8,
        replan_every=2,
        action_mode="inverse",
        inverse_vae=inverse,
        goal_key="desired_goal",
        action_low=-1e3,
        action_high=1e3,
    )
    assert planner.action_mode == "inverse" and isinstance(
        planner.action_rule, InverseDynamicsActions
    )
    env = make_maze2d_env("umaze", max_episode_steps=6, seed=0)
    env = with_policy_state(env, planner)
    rollout = env.rollout(6, policy=planner)
    for k in range(6):
        plan = rollout["planner", "trajectory"][k : k + 1]
        step = rollout["planner", "step"][k].reshape(1)
        obs = rollout["observation"][k : k + 1]
        target = layout.unpack(plan)[0][0, int(step) + 1]
        with torch.no_grad():
            want = inverse.predict(obs, target[None])
        torch.testing.assert_close(rollout["action"][k : k + 1], want)
    env.close()
    with pytest.raises(ValueError, match="inverse_vae"):
        DADPPlanner(model, horizon=8, action_mode="inverse")
    with pytest.raises(ValueError, match="action_mode"):
        DADPPlanner(model, horizon=8, action_mode="steer")
    assert isinstance(DADPPlanner(model, horizon=8, action_mode="follow").action_rule, FollowPath)


# ---------------------------------------------------------------- the planner spec


def _trained_parts():
    torch.manual_seed(0)
    layout = TransitionLayout(4, 2)
    model = TrajectoryDiffusion(TemporalUnet(6, dim=8, dim_mults=(1, 2)), layout, num_steps=3)
    vaes = {
        "forward": ForwardDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4),
        "inverse": InverseDynamicsVAE(4, 2, hidden_dim=16, latent_dim=4),
    }
    return model, vaes


def test_guided_step_bound_from_the_config_and_old_planner_files():
    """``alignment.max_shift`` reaches the guide; a planner file written before the setting
    existed (no ``max_shift`` entry) builds the paper's unbounded step."""
    model, vaes = _trained_parts()
    old = PlannerSpec(horizon=8).to_dict()
    del old["max_shift"]
    assert (
        make_planner(PlannerSpec.from_dict(old), "dadp-i", model, {}, vaes=vaes).guide.max_shift
        is None
    )
    cfg = {
        "data": {"horizon": 8},
        "env": {"kind": "locomotion"},
        "eval": {"seed": 0},
        "planner": {
            "num_candidates": 1,
            "replan_every": 1,
            "action_mode": "plan",
            "follow_gains": [10.0, 1.0],
            "lookahead": 0.25,
            "warm_start": None,
            "sampler": "ddpm",
            "num_sample_steps": None,
        },
        "guidance": {
            "alpha": 1.0,
            "lam": 0.0,
            "beta": 0.1,
            "beta_forward": None,
            "beta_inverse": None,
        },
        "alignment": {"max_shift": 2.5},
    }
    spec = planner_spec_of(cfg)
    assert spec.max_shift == 2.5
    assert make_planner(spec, "dadp-f", model, {}, vaes=vaes).guide.max_shift == 2.5
    with pytest.raises(ValueError, match="max_shift=-1.0: expected a positive number"):
        spec.replace(max_shift=-1.0)


def test_spec_builds_the_options_for_aligned_variants_only():
    model, vaes = _trained_parts()
    spec = PlannerSpec(
        horizon=8,
        schedule="gated",
        gate_steps=2,
        guide_target="x0",
        n_guide_steps=2,
        final_step="clipped",
        max_shift=5.0,
        rollout="track",
        rollout_steps=2,
        projection_steps=5,
        projection_hold="positions",
        projection_proximity=0.1,
        ranking="rollout",
        num_candidates=3,
        action_mode="inverse",
    )
    assert PlannerSpec.from_dict(spec.to_dict()) == spec
    aligned = make_planner(spec, "dadp-f", model, {}, vaes=vaes)
    g = aligned.guide
    assert (g.schedule, g.gate_steps, g.target, g.n_guide_steps, g.final_step, g.max_shift) == (
        "gated",
        2,
        "x0",
        2,
        "clipped",
        5.0,
    )
    assert (
        isinstance(aligned.proposal.x0_hook, ModelRollout)
        and aligned.proposal.x0_hook.mode == "track"
    )
    assert (
        isinstance(aligned.proposal.refine, ConsistencyProjection)
        and aligned.proposal.refine.beta_forward == 1.0
    )
    assert aligned.proposal.refine.frozen.tolist() == [
        False,
        False,
        True,
        True,
        False,
        False,
    ]  # positions
    assert isinstance(aligned.proposal.ranker, RolloutRanker)
    assert aligned.proposal.num_candidates == 3  # ranked by the rollout, though there is no J
    assert isinstance(aligned.action_rule, InverseDynamicsActions)
    plain = make_planner(
        spec, "diffuser", model, {}, vaes=vaes
    )  # the ablation: same execution, no alignment
    assert (
        plain.proposal.x0_hook is None
        and plain.proposal.refine is None
        and plain.proposal.ranker is None
    )
    assert isinstance(plain.action_rule, InverseDynamicsActions)
    inverse_only = make_planner(spec.replace(rollout=None), "dadp-i", model, {}, vaes=vaes)
    assert (
        inverse_only.proposal.refine.beta_inverse == 1.0
        and inverse_only.proposal.refine.beta_forward == 0.0
    )
    torch.manual_seed(0)
    out = aligned(__import__("tensordict").TensorDict({"observation": torch.zeros(2, 4)}, [2]))
    assert torch.isfinite(out["action"]).all()


@pytest.mark.parametrize(
    "changes, vaes, match",
    [
        ({"action_mode": "inverse"}, ("forward",), "inverse dynamics VAE"),
        ({"rollout": "track"}, ("forward",), "inverse dynamics VAE"),
        ({"ranking": "rollout"}, ("inverse",), "ranking='rollout' needs the run's forward"),
    ],
)
def test_spec_options_fail_clearly(changes, vaes, match):
    """A planner that needs a part the run lacks fails when it is built, naming the part."""
    model, all_vaes = _trained_parts()
    spec = PlannerSpec(horizon=8).replace(**changes)
    with pytest.raises(ValueError, match=match):
        make_planner(spec, "dadp-f", model, {}, vaes={k: all_vaes[k] for k in vaes})


@pytest.mark.parametrize(
    "changes, match",
    [
        (
            {"projection_hold": "velocities"},
            r"projection_hold='velocities': expected one of \[None, 'positions'\]",
        ),
        ({"ranking": "value"}, r"ranking='value': expected one of \['return', 'rollout'\]"),
        ({"schedule": "gated"}, r"schedule='gated' needs gate_steps"),
        ({"guide_target": "x1"}, r"guide_target='x1': expected one of"),
        ({"rollout_mix": 0.0}, r"rollout_mix=0.0: expected a number in \(0, 1\]"),
        ({"eta": 1.5}, r"eta=1.5: expected a number in \[0, 1\]"),
        ({"warm_start": -1}, r"warm_start=-1: expected an integer >= 0"),
        ({"n_guide_steps": 0}, r"n_guide_steps=0: expected an integer >= 1"),
        ({"max_shift": 0.0}, r"max_shift=0.0: expected a positive number, or None"),
        ({"projection_lr": -1.0}, r"projection_lr=-1.0: expected a positive number"),
    ],
)
def test_spec_refuses_a_setting_out_of_its_range(changes, match):
    """Every setting is checked where it is defined: a spec out of range is never made."""
    with pytest.raises(ValueError, match=match):
        PlannerSpec(horizon=8).replace(**changes)


def test_inverse_rule_from_the_nearest_planned_state():
    """index="nearest": the target is the planned state after the one nearest the agent."""
    rule = InverseDynamicsActions(Integrator("inverse"), LAYOUT, index="nearest")
    plan = LAYOUT.pack(torch.arange(5.0)[None, :, None].expand(1, 5, 2), torch.zeros(1, 5, 2))
    step = torch.tensor([0])  # ignored: the plan's first states may not continue from s_0
    action, progress = rule(torch.tensor([[2.2, 2.2]]), plan, step, torch.tensor([0]))
    torch.testing.assert_close(action, torch.tensor([[0.8, 0.8]]))  # towards planned state 3
    assert progress.tolist() == [2]
    # pushed back: progress never goes back, the target stays beyond it
    action, progress = rule(torch.tensor([[0.0, 0.0]]), plan, step, progress)
    assert progress.tolist() == [2]
    torch.testing.assert_close(action, torch.tensor([[3.0, 3.0]]))
    ahead = InverseDynamicsActions(Integrator("inverse"), LAYOUT, index="nearest", steps_ahead=2)
    torch.testing.assert_close(
        ahead(torch.tensor([[2.2, 2.2]]), plan, step, torch.tensor([0]))[0],
        torch.tensor([[1.8, 1.8]]),
    )
    with pytest.raises(ValueError, match="index"):
        InverseDynamicsActions(Integrator("inverse"), LAYOUT, index="closest")


def _bench():
    from conftest import module_from_file

    return module_from_file("benchmarks/alignment_options.py")


def test_pooled_seeds_and_the_claim_rule(tmp_path):
    """Hand-worked: option = diffuser + 2 on every episode of every seed → paired +2 ± 0, "better"."""
    import json

    bench = _bench()
    paths = []
    for seed, base in enumerate([10.0, 20.0, 30.0]):

        def row(name, shift, sim, base=base):
            scores = [base + shift + d for d in (-1.0, 0.0, 1.0)]
            return {
                "name": name,
                "variant": "x",
                "score_mean": sum(scores) / 3,
                "score_se": 0.0,
                "scores": scores,
                "seconds_per_plan": 0.1,
                "plan_check": {
                    "sim_e_normalized": sim,
                    "sim_e_first_normalized": 0.0,
                    "sim_e_last_normalized": 0.0,
                    "success_rate": 1.0,
                },
            }

        rows = [row("diffuser", 0.0, 2.0), row("option", 2.0, 1.0), row("noisy", (-1) ** seed, 2.0)]
        path = tmp_path / f"seed{seed}.json"
        path.write_text(json.dumps({"episodes": 3, "rows": rows}))
        paths.append(path)
    lines = {
        line.split("|")[1].strip(): line.split("|")[2:-1]
        for line in bench.pool(paths).splitlines()
        if line.startswith("| ") and not line.startswith("| row")
    }
    score, seeds, episodes, counts, verdict, _, _, rel, vae = (c.strip() for c in lines["option"])
    assert score == "22.0 ± 5.8" and seeds == "+2.0 ± 0.0" and episodes == "+2.0 ± 0.0"
    assert counts == "9 / 0" and verdict == "better" and rel == "-50 ± 0 %"
    assert vae == "nan ± nan"  # no E^F recorded in these rows
    assert lines["noisy"][4].strip() == "no difference"
    table = bench.table(json.loads(paths[0].read_text())["rows"])
    assert "| option | x | 12.0 ± 0.0 | +2.0 ± 0.0 |" in table
    # rows of one seed measured in separate processes (one file per row) pool to the same table
    split = []
    for seed, path in enumerate(paths):
        for row in json.loads(path.read_text())["rows"]:
            one = tmp_path / f"seed{seed}-{row['name']}.json"
            one.write_text(
                json.dumps({"source": "run", "seed": seed, "episodes": 3, "rows": [row]})
            )
            split.append(one)
    assert bench.pool(split) == bench.pool(paths)
