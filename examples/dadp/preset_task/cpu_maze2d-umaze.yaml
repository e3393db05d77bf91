# @package _global_
# The README main job: Maze2D U-Maze sized for 2 CPU cores (about 20 min), chosen on validation episodes
# (eval.seed=100; docs/alignment.md has every configuration tried): the paper's horizon 128 and
# U-Net levels (1, 4, 8) at width 16 (0.92M parameters, 2.8x the updates per minute of width 32),
# N = 32 diffusion steps predicting tau^0 with clipping (Diffuser's maze2d config), 8000 updates on
# 200k generated steps, replanning every 32 steps and following each plan's path with the data's
# PD controller. beta_F 0.1 / beta_I 0.01: beta_I >= 0.1 makes DADP-I's plans diverge on U-Maze.
# dadp-f-final: the alignment option chosen on validation for consistent plans (docs/alignment.md,
# "Alignment that aligns?"): the finished plan guided alone, 10 inner steps of beta_F 10 at the
# clipped variance of the last step, beside the paper's Eq. 19 (dadp-f) and its ablation (diffuser).
data: {steps: 200_000, horizon: 128}
diffusion: {dim: 16, num_steps: 32, prediction_type: sample, clip_denoised: true, steps: 8000}
dynamics: {steps: 10_000}
guidance: {beta: 0.1, beta_forward: 0.1, beta_inverse: 0.01}
planner: {action_mode: follow, replan_every: 32, num_candidates: 1}
planners:
  dadp-f-final: {variant: dadp-f, beta_forward: 10.0, schedule: gated, gate_steps: 1, final_step: clipped, n_guide_steps: 10}
eval: {episodes: 50, variants: [diffuser, dadp-f, dadp-i, dadp-f-final]}
