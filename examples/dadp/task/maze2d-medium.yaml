# @package _global_
# Maze2D: D4RL's fixed evaluation goal, inpainted as s_T; episodes of 600 steps.
# Paper / Diffuser settings (App. C; Diffuser's maze2d config where the paper defers):
# horizon 256, 256 diffusion steps, U-Net dim 32 (1, 4, 8), Limits normalization,
# tau^0 prediction with clipping (Diffuser's maze2d branch: predict_epsilon False, clip_denoised True),
# batch 32 x 2 accumulated, lr 2e-4, EMA 0.995 every 10 updates from update 2000,
# plan once per episode and track it with Diffuser's rule.
env: {kind: maze2d, name: medium, multi_goal: false}
data: {steps: 2_000_000, horizon: 256, pad: false, normalizer: limits, goal_segmentation: true}
diffusion: {dim: 32, dim_mults: [1, 4, 8], num_steps: 256, prediction_type: sample, clip_denoised: true, action_weight: 1.0, condition_on_goal: true, steps: 2_000_000}
return_model: {enabled: false}
dynamics: {steps: 200_000}
guidance: {alpha: 1.0, lam: 0.0, beta: 0.1}
planner: {action_mode: track, replan_every: null, num_candidates: 1}
eval: {episodes: 100}
