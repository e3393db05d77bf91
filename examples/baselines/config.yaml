# TorchRL offline baselines on the DADP example's data and evaluation.
defaults:
  - _self_
  - task: maze2d-umaze
  - algo: iql
  - preset: cpu         # cpu: 200k-step files, 20 episodes; paper: D4RL's sizes, 100 episodes
  - override hydra/launcher: local   # sweeps (-m): local processes; slurm, submitit_local

env:
  kind: maze2d
  name: umaze
  multi_goal: false
  max_episode_steps: null

data:                   # must match the DADP run compared against (examples/dadp, preset=cpu)
  source: null          # null: the generated file in data.cache (generated when absent)
  frame: auto           # maze2d sources: auto | d4rl (D4RL's (row, col) frame, converted) | pointmaze
  level: medium
  run: null
  steps: 200_000
  seed: 0
  cache: datasets

network:
  hidden: 256
  layers: 2

optim:
  steps: 20_000
  batch_size: 256
  lr: 3.0e-4
  gamma: 0.99
  tau: 0.005

eval:
  episodes: 20
  seed: null            # the episodes' seed; null: 1000 * seed (each training seed its own episodes)

logger:
  backend: csv          # csv | tensorboard | wandb | none
  exp_name: ${algo.name}_${env.name}
  log_interval: 500

checkpoint_interval: 5000
seed: 0
device: auto              # auto (CUDA when available, else CPU) | cpu | cuda | cuda:1 ...
threads: null              # torch threads; null: the CPUs a cluster job was allotted (SLURM_CPUS_PER_TASK,
                          # the launcher's cpus_per_task), else 2 (torchrl_dadp.runtime.job_threads)
deterministic: false      # true: the same bits on any x86-64 host (CPU kernels pinned to AVX2;
                          # runtime.deterministic, docs/reliability.md); on the command line
keep_freed_memory: true   # keep freed memory in the process (glibc): faster planning on CPU

hydra:
  run:
    dir: outputs/baselines/${hydra:runtime.choices.task}/${algo.name}
  sweep:                # -m: <dir>/<subdir> per job (the layout sota-check/collect.py reads)
    dir: multirun/baselines/${hydra:runtime.choices.preset}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.task}/${algo.name}/seed${seed}
  job:
    chdir: true
