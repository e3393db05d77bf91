# @package _global_
# The README main job: Maze2D U-Maze sized for 2 CPU cores (<= 20 min), chosen by measurement
# (README, "End to end"): the paper's horizon 128 and U-Net dim 32 (1, 4, 8), but N = 32 diffusion
# steps with x0-prediction and clipping, 3600 updates on 200k generated steps, replanning every
# 32 steps and following each plan's path with the data's PD controller. beta_I is the low end
# of the paper's range: 0.1 pulled U-Maze plans straight through the wall.
data: {steps: 200_000, horizon: 128}
diffusion: {num_steps: 32, prediction_type: sample, clip_denoised: true, steps: 3600}
dynamics: {steps: 10_000}
guidance: {beta: 0.1, beta_forward: 0.1, beta_inverse: 0.01}
planner: {action_mode: follow, replan_every: 32, num_candidates: 1}
eval: {episodes: 20}
