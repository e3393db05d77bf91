# @package _global_
# Your own env and data: any registered Gymnasium id (env.name=Pendulum-v1; "module:Id" imports
# module first) or, with env.kind=custom, the TorchRL env a factory returns when called without
# arguments (env.name=package.module:make_env, env.max_episode_steps required, logger.exp_name a
# plain name of your choice), trained on your
# dataset (data.source: a D4RL-format HDF5 file, d4rl:<name> or minari:<id>), e.g.
#   python examples/dadp/dadp.py task=gym env.name=Pendulum-v1 data.source=pendulum.hdf5
# env.observation_key / env.goal_key name the env's state and goal entries (a goal is inpainted
# as s_T: set diffusion.condition_on_goal=true with it). The app checks the env with TorchRL's
# check_env_specs and against the dataset's sizes before training; scores are raw returns, and
# plans are not replayed in a simulator (eval.check_plans does not apply).
# Otherwise Diffuser's locomotion settings (task/hopper-medium.yaml): H = 32, N = 20, tau^0
# prediction, Gaussian normalization, padded episode ends, J ranking the candidates, replanning
# every step.
env: {kind: gym, name: null, observation_key: observation, goal_key: null}
data: {source: null, horizon: 32, pad: true, normalizer: gaussian, goal_segmentation: false}
diffusion: {dim: 32, dim_mults: [1, 2, 4, 8], num_steps: 20, prediction_type: sample, clip_denoised: false, action_weight: 10.0, condition_on_goal: false, steps: 1_000_000}
return_model: {enabled: true, discount: 0.997, terminal_penalty: 0.0, steps: 200_000}
dynamics: {steps: 200_000}
guidance: {alpha: 1.0, lam: 0.9, beta: 0.1}
planner: {action_mode: plan, replan_every: 1, num_candidates: 64}
eval: {episodes: 100}
