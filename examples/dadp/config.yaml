# DADP end to end: dataset -> dynamics VAEs -> return predictor -> diffusion (+EMA) -> evaluation.
# Every stage writes a checkpoint under the run folder and is skipped when it exists.
# Composition: these defaults < task/<task> (the paper's settings for the task) < preset/<preset>
# (cpu: 2-core sizes, paper: the task's values, smoke: seconds) < preset_task/<preset>_<task>
# (a task tuned by measurement for a preset, when there is one).
defaults:
  - planner_schema      # planner:, guidance:, alignment: every PlannerSpec field at its default
  - _self_
  - task: maze2d-umaze
  - preset: cpu
  - optional preset_task: ${preset}_${task}
  - override hydra/launcher: local   # sweeps (-m): local processes; slurm, submitit_local

env:
  kind: maze2d          # maze2d | locomotion (set by the task) | gym | custom (your env: task=gym)
  name: umaze           # maze name, Gymnasium id, or (custom) a factory package.module:function
  multi_goal: false
  max_episode_steps: null   # null: the task's (gym: the id's registered limit)
  observation_key: observation  # gym / custom: the env's entry holding the state
  goal_key: null        # gym / custom: the env's goal entry, inpainted as s_T (null: no goal)

data:
  source: null          # null: generate (maze2d) or use the shipped SAC actors (locomotion); a
                        # path (relative: to where the app was started), d4rl:<name> or minari:<id>
  frame: auto           # maze2d sources: auto | d4rl (D4RL's (row, col) frame, converted) | pointmaze
  level: medium         # locomotion level when generating
  run: null             # SAC run folder (examples/sac) for medium-replay, or instead of the shipped actors
  steps: 200_000
  seed: 0
  cache: datasets       # generated files, relative to the directory dadp.py is started from
  horizon: 32
  pad: false
  goal_segmentation: true   # maze2d: Diffuser's goal-departure episodes
  normalizer: limits    # limits | gaussian

diffusion:
  dim: 32
  dim_mults: [1, 2, 4]
  num_steps: 20
  prediction_type: epsilon
  clip_denoised: false
  action_weight: 1.0
  condition_on_goal: true
  first_transition_weight: 1.0   # loss factor on index 1 (s_1, a_1; the paper's: 1)
  last_transition_weight: 1.0    # loss factor on index H-2 (into the goal; the paper's: 1)
  start_relative: false # plan states as offsets from s_0 (prediction_type: sample; the paper's: false)
  lr: 2.0e-4
  attention: false       # linear attention in the U-Net (Diffuser's HalfCheetah)
  batch_size: 32
  gradient_accumulate_every: 2   # Diffuser's trainer: 2 batches per update (an effective 64)
  steps: 2000
  ema_decay: 0.995
  ema_update_every: 10  # Diffuser's trainer: EMA every 10 updates,
  ema_start_step: 2000  # a copy of the model before update 2000
  autocast: null        # bfloat16: forward passes under torch.autocast (null: float32)
  snapshots: []         # update counts at which the EMA model is also saved as
                        # checkpoints/snapshots/diffusion_<count>.pt (a compute curve from one run)

return_model:
  enabled: false
  dim: 32
  dim_mults: [1, 2, 4, 8]
  discount: 0.99
  terminal_penalty: 0.0
  lr: 2.0e-4
  batch_size: 32
  gradient_accumulate_every: 2   # Diffuser's value trainer alike
  steps: 1000

dynamics:
  hidden_dim: 256
  latent_dim: 32
  kl_weight: 0.1
  lr: 1.0e-3
  batch_size: 64        # transitions (i.i.d.), App. C.3
  steps: 20_000
  validation_fraction: 0.1    # the last 10 % of the transitions held out (App. C.3)
  validation_interval: 1000   # updates between held-out evaluations; the best VAE is kept

# The planner's settings: planner:, guidance: and alignment: hold every field of
# torchrl_dadp.modules.PlannerSpec under its own name, at the spec's default (the structured config
# "planner_schema", registered by the app), so any of them can be set without "+", e.g.
#   planner.goal_hold=0.5  guidance.beta_forward=0.5  alignment.projection_steps=50
# A task file sets what its task needs (action_mode, replan_every, num_candidates, alpha, lam,
# beta); the settings and their ranges are documented in PlannerSpec.
#   guidance:  alpha (α), lam (λ), beta (β), beta_forward / beta_inverse (per-variant β; null: beta),
#              compile (torch.compile the guidance gradient), energy_dtype (bfloat16: the VAE MLPs)
#   alignment: the aligned variants' options beyond Eq. 19 (docs/alignment.md): schedule, gate_steps,
#              max_variance, guide_target, n_guide_steps, final_step, max_shift, rollout (+ _steps,
#              _mix), projection_steps (+ _lr, _beta, _proximity, _hold), ranking; "diffuser" never
#              uses them: it stays the ablation
#   planner:   num_candidates, replan_every (null: once per episode), action_mode (plan | track |
#              follow | inverse), follow_gains, lookahead, warm_start, inverse_index, goal_speed,
#              goal_hold, goal_arrival (goal-aware replanning), sampler, num_sample_steps, eta

# Named planners evaluated beside eval.variants when listed there: name -> {variant, PlannerSpec
# changes}; load_planner(run, name) rebuilds them. On the command line:
#   +planners.dadp-f-track="{variant: dadp-f, rollout: track}" eval.variants=[diffuser,dadp-f,dadp-f-track]
planners: {}

eval:
  episodes: 20
  seed: null            # the episodes' seed; null: 1000 * seed (each training seed its own episodes)
  tag: ""               # results_<tag>.md/json (sweeps of planner settings in one run folder)
  every: 0              # >0: evaluate the EMA diffusion model every this many updates as each
  every_episodes: 5     #     planner of curve_variants, on this many episodes (<variant>/score,
  curve_variants: [diffuser, dadp-f, dadp-i]   # curve.json, curve.png)
  variants: [diffuser, dadp-f, dadp-i]
  check_plans: 400      # plans per variant checked in the simulator (null: all)
  batched: true         # all episodes at once (a SerialEnv; one denoiser batch per replanning step);
                        # false: one after the other through TorchRL's Evaluator

optim:
  clip_norm: null       # gradient-norm clipping in every stage (null: none)

logger:
  backend: csv          # csv | tensorboard | wandb | none
  exp_name: dadp_${env.name}
  log_interval: 50      # updates between logged losses

checkpoint_interval: 500   # updates between trainer checkpoints (resume after an interruption)

seed: 0
device: auto              # auto (CUDA when available, else CPU) | cpu | cuda | cuda:1 ...
threads: null              # torch threads; null: the CPUs a cluster job was allotted (SLURM_CPUS_PER_TASK,
                          # the launcher's cpus_per_task), else 2 (torchrl_dadp.runtime.job_threads)
deterministic: false      # true: the same bits on any x86-64 host (CPU kernels pinned to AVX2;
                          # runtime.deterministic, docs/reliability.md); on the command line
keep_freed_memory: true   # keep freed memory in the process (glibc): faster planning on CPU

hydra:
  run:
    dir: outputs/dadp/${hydra:runtime.choices.task}/${hydra:runtime.choices.preset}
  sweep:                # -m: <dir>/<subdir> per job (the layout sota-check/collect.py reads)
    dir: multirun/dadp/${hydra:runtime.choices.preset}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.task}/seed${seed}
  output_subdir: .hydra/${eval.tag}   # tagged evaluations of one run folder keep their own
  job:
    chdir: true
