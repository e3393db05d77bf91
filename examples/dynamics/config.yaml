# Train the forward and inverse dynamics VAEs (paper §3.4, App. C.3) and report held-out MSE (Table 4).
defaults:
  - _self_
  - override hydra/launcher: local   # sweeps (-m): local processes; slurm, submitit_local

data:
  source: null          # a dataset source for load_offline_dataset; null generates data.task
  maze: umaze
  task: maze2d-${data.maze}   # maze2d-<maze>, or <env>-<level> for MuJoCo (hopper-medium, ...)
  run: null             # MuJoCo: a SAC run folder (examples/sac) for medium-replay or other actors
  steps: 200_000
  seed: 0
  cache: datasets       # generated files go here (relative to the run folder's parent)
  test_fraction: 0.1    # held out by episode order: the last 10 % of transitions
  normalizer: auto      # the app's: limits for the mazes, gaussian for MuJoCo (or limits | gaussian)

dynamics:
  hidden_dim: 256
  latent_dim: 32
  kl_weight: 0.1        # 1.0 is the plain ELBO; 0.1 keeps more of x in z (see README, Table 4)
  mse_weight: 1.0
  residual: true        # forward model predicts s' - s
  validation_interval: 1000   # updates between held-out evaluations; the best VAE is kept

optim:
  lr: 1.0e-3
  batch_size: 64
  steps: 20_000

logger:
  backend: csv
  log_interval: 100
  exp_name: dynamics_${data.task}

seed: 0
threads: null              # torch threads; null: the CPUs a cluster job was allotted (SLURM_CPUS_PER_TASK,
                          # the launcher's cpus_per_task), else 2 (torchrl_dadp.runtime.job_threads)
deterministic: false      # true: the same bits on any x86-64 host (CPU kernels pinned to AVX2;
                          # runtime.deterministic, docs/reliability.md); on the command line

hydra:
  run:
    dir: outputs/dynamics/${data.task}
  sweep:                # -m: <dir>/<subdir> per job (the layout sota-check/collect.py reads)
    dir: multirun/dynamics/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${data.task}
  job:
    chdir: true
