# @package _global_
# Seconds-long locomotion settings for tests (random Hopper data, tiny networks).
env: {kind: locomotion, name: Hopper-v5}
data: {level: random, steps: 3000, horizon: 8, pad: true, normalizer: gaussian, goal_segmentation: false}
diffusion: {dim: 8, dim_mults: [1, 2], num_steps: 4, steps: 5, batch_size: 8, action_weight: 10.0, condition_on_goal: false}
return_model: {enabled: true, steps: 5, batch_size: 8, dim: 8, dim_mults: [1, 4]}
dynamics: {hidden_dim: 32, latent_dim: 8, steps: 5, batch_size: 16}
guidance: {lam: 0.9, beta: 0.1}
planner: {action_mode: plan, replan_every: 2, num_candidates: 2}
eval: {episodes: 2}
