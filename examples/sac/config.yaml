# SAC with TorchRL's own pieces, saving actor checkpoints and the replay buffer along training:
# the behaviour policies of the D4RL-protocol locomotion datasets (torchrl_dadp.data.generation).
env:
  name: Hopper-v5
  seed: 0

collector:
  total_frames: 300_000
  init_random_frames: 5_000
  frames_per_batch: 1_000

replay_buffer:
  batch_size: 256

optim:
  utd_ratio: 1.0
  lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  alpha_init: 1.0

network:
  hidden_sizes: [256, 256]

checkpoint:
  every_frames: 10_000
  resume: true  # continue from state.pt when the run folder has one
  eval_episodes: 5

logger:
  backend: csv
  exp_name: sac_${env.name}_seed${env.seed}

threads: 1

hydra:
  run:
    dir: outputs/sac/${env.name}/seed${env.seed}
  job:
    chdir: true
