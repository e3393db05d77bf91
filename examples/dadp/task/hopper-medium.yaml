# @package _global_
# Diffuser's locomotion settings (H = 32, N = 20, a_0 weight 10, Gaussian normalization, padding,
# value guidance with 64 candidates, replanning every step) on our generated hopper-medium data.
env: {kind: locomotion, name: Hopper-v5}
data: {level: medium, steps: 1_000_000, horizon: 32, pad: true, normalizer: gaussian, goal_segmentation: false}
diffusion: {dim_mults: [1, 2, 4, 8], num_steps: 20, action_weight: 10.0, condition_on_goal: false}
return_model: {enabled: true, discount: 0.997, terminal_penalty: -100.0}
guidance: {lam: 0.9, beta: 0.1}
planner: {action_mode: plan, replan_every: 1, num_candidates: 64}
eval: {episodes: 10}
