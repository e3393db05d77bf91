#!/usr/bin/env bash
# CPU mini version of Table 2 (MuJoCo locomotion) on 2 cores: one training seed per dataset at the cpu
# preset's data size (200k-step files) with table3_mini.sh's recipe at STEPS diffusion updates (2000
# return-model updates, 5000 per VAE), EPISODES full-length episodes (1000 steps), Diffuser / DADP-F /
# DADP-I with 3-step DDIM replanning every step, and TorchRL's IQL and CQL on the same data and episodes.
# Datasets: LEVELS (medium; "medium medium-expert" for both) of every env whose SAC actors ship with the
# package (torchrl_dadp/assets/sac; an env without them is skipped with a message); medium-replay only
# when SAC_RUN_<Env> names a SAC run folder (re-running SAC to its medium frames takes hours on a CPU).
# JOBS=2 (the default) runs two jobs at a time at one thread each, from one queue of the three sweeps
# (common.sh's job slots): every dataset's planners first (the longest episodes first: HalfCheetah
# never terminates), then every dataset's baselines, each as a slot frees.
# The run of 2026-12-17 (821dab9) ran the six medium / medium-expert datasets at 2000 updates and 5
# episodes (about 88 min): only Hopper's planners had learned anything, hence this recipe, measured
# from a fresh clone in 59 min 37 s on 2026-12-18 (docs/locomotion.md). Medium-expert too (LEVELS)
# doubles the planners' part: not a 90-minute mini here.
#   bash sota-check/table2_mini.sh   -> sota-check/results/mini_table2.md
#   LEVELS="medium medium-expert" bash sota-check/table2_mini.sh
#   SAC_RUN_HalfCheetah=outputs/sac/HalfCheetah-v5/seed0 bash sota-check/table2_mini.sh
PRESET=cpu
SEEDS=${SEEDS:-0}
RUNS=${RUNS:-sota-check/runs/mini_table2}
STEPS=${STEPS:-4000}
EPISODES=${EPISODES:-10}
LEVELS=${LEVELS:-medium}
JOBS=${JOBS:-2}
source "$(dirname "$0")/common.sh"
declare -A ids=([hopper]=Hopper-v5 [walker2d]=Walker2d-v5 [halfcheetah]=HalfCheetah-v5)
tasks=()
for env in halfcheetah walker2d hopper; do
  if [ ! -f "torchrl_dadp/assets/sac/${ids[$env]}/selection.json" ]; then
    echo "table2_mini: skipping $env: no SAC actors ship for ${ids[$env]}" >&2
    continue
  fi
  levels=$LEVELS
  var="SAC_RUN_${ids[$env]%%-*}"
  if [ -n "${!var:-}" ]; then levels="$levels medium-replay"; else
    echo "table2_mini: skipping $env-medium-replay: set $var to a SAC run folder" >&2
  fi
  for level in $levels; do tasks+=("$env-$level"); done
done
dadp_sweep task="$(csv "${tasks[@]}")" diffusion.steps="$STEPS" return_model.steps=2000 \
  dynamics.steps=5000 eval.episodes="$EPISODES" eval.check_plans=100 \
  planner.sampler=ddim planner.num_sample_steps=3 planner.replan_every=1
baseline_sweep task="$(csv "${tasks[@]}")" algo=iql optim.steps=5000 eval.episodes="$EPISODES"
baseline_sweep task="$(csv "${tasks[@]}")" algo=cql optim.steps=1500 eval.episodes="$EPISODES"
collect table2 "$RESULTS/mini_table2.md"
finish
