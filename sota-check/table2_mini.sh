#!/usr/bin/env bash
# CPU mini version of Table 2 (MuJoCo locomotion), <= 90 min on 2 cores: one training seed per dataset
# at the cpu preset's sizes (200k-step files, STEPS diffusion updates, 1000 return-model and 3000 VAE
# updates), EPISODES full-length episodes (1000 steps), Diffuser / DADP-F / DADP-I with 3-step DDIM
# replanning every step (table3_mini.sh's setting), and TorchRL's IQL and CQL on the same data and
# episodes. Datasets: medium and medium-expert of every env whose SAC actors ship with the package
# (torchrl_dadp/assets/sac; an env without them is skipped with a message), medium-replay only when
# SAC_RUN_<Env> names a SAC run folder (re-running SAC to its medium frames takes hours on a CPU).
# JOBS=2 (the default) runs two datasets side by side at one thread each.
#   bash sota-check/table2_mini.sh   -> sota-check/results/mini_table2.md
#   SAC_RUN_HalfCheetah=outputs/sac/HalfCheetah-v5/seed0 bash sota-check/table2_mini.sh
PRESET=cpu
SEEDS=${SEEDS:-0}
RUNS=${RUNS:-sota-check/runs/mini_table2}
STEPS=${STEPS:-3000}
EPISODES=${EPISODES:-5}
JOBS=${JOBS:-2}
source "$(dirname "$0")/common.sh"
PLANNER=(planner.sampler=ddim planner.num_sample_steps=3 planner.replan_every=1)
declare -A ids=([hopper]=Hopper-v5 [walker2d]=Walker2d-v5 [halfcheetah]=HalfCheetah-v5)
task_runs() {  # every seed of one dataset: DADP's three variants, then IQL and CQL
  local task=$1 seed
  for seed in $SEEDS; do
    dadp "$task" "$seed" diffusion.steps="$STEPS" return_model.steps=1000 dynamics.steps=3000 \
      eval.episodes="$EPISODES" eval.check_plans=100 "${PLANNER[@]}"
    baseline "$task" iql "$seed" optim.steps=5000 eval.episodes="$EPISODES"
    baseline "$task" cql "$seed" optim.steps=1500 eval.episodes="$EPISODES"
  done
}
for env in hopper walker2d halfcheetah; do
  if [ ! -f "torchrl_dadp/assets/sac/${ids[$env]}/selection.json" ]; then
    echo "table2_mini: skipping $env: no SAC actors ship for ${ids[$env]}" >&2
    continue
  fi
  levels="medium-expert medium"
  var="SAC_RUN_${ids[$env]%%-*}"
  if [ -n "${!var:-}" ]; then levels="$levels medium-replay"; else
    echo "table2_mini: skipping $env-medium-replay: set $var to a SAC run folder" >&2
  fi
  for level in $levels; do spawn "$env-$level" task_runs "$env-$level"; done
done
join
python sota-check/collect.py table2 "$RUNS" "$RESULTS/mini_table2.md"
