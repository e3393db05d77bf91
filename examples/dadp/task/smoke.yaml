# @package _global_
# Seconds-long settings for tests: tiny data, tiny networks, a few steps of everything.
env: {kind: maze2d, name: umaze, multi_goal: false, max_episode_steps: 30}
data: {steps: 5000, horizon: 16}
diffusion: {dim: 8, dim_mults: [1, 2], num_steps: 4, steps: 5, batch_size: 8}
dynamics: {hidden_dim: 32, latent_dim: 8, steps: 5, batch_size: 16}
eval: {episodes: 2}
