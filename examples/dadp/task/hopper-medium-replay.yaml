# @package _global_
# Hopper-v5 medium-replay. Paper / Diffuser locomotion settings: H = 32, N = 20, U-Net (1, 2, 4, 8),
# a_0 loss weight 10, Gaussian normalization, padded episode ends, return predictor J
# (discount 0.997, terminal penalty -100) ranking 64 candidates, replanning every step,
# lambda 0.9, beta 0.1, 100 episodes. Generated data needs SAC actors for Hopper-v5
# (shipped: Hopper-v5, HalfCheetah-v5, Walker2d-v5) and medium-replay a SAC run folder (data.run); or pass data.source.
# The U-Net predicts tau^0, as Diffuser's locomotion config (predict_epsilon=False): with epsilon and
# N = 20 the first reverse step multiplies the epsilon error by 31.6 (README, "Models and losses").
env: {kind: locomotion, name: Hopper-v5}
# data.run: the SAC run folder whose replay buffer is the data, from $SAC_RUN_Hopper when set
data: {level: medium-replay, run: '${oc.env:SAC_RUN_Hopper,null}', steps: 1_000_000, horizon: 32, pad: true, normalizer: gaussian, goal_segmentation: false}
diffusion: {dim: 32, dim_mults: [1, 2, 4, 8], num_steps: 20, prediction_type: sample, clip_denoised: false, action_weight: 10.0, condition_on_goal: false, steps: 1_000_000}
return_model: {enabled: true, discount: 0.997, terminal_penalty: -100.0, steps: 200_000}
dynamics: {steps: 200_000}
guidance: {alpha: 1.0, lam: 0.9, beta: 0.1}
planner: {action_mode: plan, replan_every: 1, num_candidates: 64}
eval: {episodes: 100}
