# @package _global_
# Seconds-long settings for tests, with any task: tiny data (random-policy data for
# locomotion), tiny networks, a few updates of everything, two short episodes.
env: {max_episode_steps: 30}
data: {steps: 5000, level: random, horizon: 16}
diffusion: {dim: 8, dim_mults: [1, 2], attention: false, num_steps: 4, steps: 5, batch_size: 8, gradient_accumulate_every: 1, ema_update_every: 1, ema_start_step: 0}
return_model: {steps: 5, batch_size: 8, dim: 8, dim_mults: [1, 4], gradient_accumulate_every: 1}
dynamics: {hidden_dim: 32, latent_dim: 8, steps: 5, batch_size: 16}
planner: {num_candidates: 2, replan_every: 8}
eval: {episodes: 2}
logger: {log_interval: 1}
