#!/usr/bin/env bash
# Table 4: held-out (last 10 %) MSE of the forward and inverse dynamics VAEs beside the paper's values
# (examples/dynamics/train_dynamics.py), Maze2D U / M / L and the MuJoCo rows.
#   STEPS=20000 bash sota-check/table4.sh                       -> sota-check/results/table4.md
# MuJoCo rows: a D4RL file under $D4RL_DATASET_DIR (<task>-v2.hdf5) is used when present; otherwise
# the data are generated, which needs the env's SAC actors (shipped: Hopper-v5; medium-replay also
# needs a SAC run folder, RUN_<ENV>=outputs/sac/<Env>-v5/seed0). Rows that cannot be made are listed
# as skipped. Each task is a sweep of its own (its data source and size differ), on LAUNCHER.
source "$(dirname "$0")/common.sh"
# D4RL dataset sizes (the paper's data); the cpu preset uses 200k steps everywhere; DATA_STEPS wins
data_steps() {
  if [ -n "${DATA_STEPS:-}" ]; then echo "$DATA_STEPS"; return; fi
  if [ "$PRESET" = cpu ]; then echo 200000; return; fi
  case "$1" in
    *-umaze) echo 1000000 ;;
    maze2d-medium) echo 2000000 ;;
    *-large) echo 4000000 ;;
    *) echo 1000000 ;;  # MuJoCo; medium-expert: per half (medium, then expert), as D4RL's
  esac
}
STEPS=${STEPS:-20000}
TASKS=${TASKS:-"maze2d-umaze maze2d-medium maze2d-large hopper-medium hopper-medium-replay hopper-medium-expert walker2d-medium walker2d-medium-replay walker2d-medium-expert halfcheetah-medium halfcheetah-medium-replay halfcheetah-medium-expert"}
D4RL_DIR=${D4RL_DATASET_DIR:-$HOME/.d4rl/datasets}
out="$RESULTS/table4.md"
: > "$out.tmp"
for task in $TASKS; do
  env=${task%%-*}
  extra=()
  if [ "$env" != maze2d ]; then
    run_var="RUN_$(echo "$env" | tr '[:lower:]' '[:upper:]')"
    if [ -f "$D4RL_DIR/$task-v2.hdf5" ]; then
      extra=(data.source="d4rl:$task-v2")
    elif [ "$env" != hopper ] && [ -z "${!run_var:-}" ]; then
      echo "skipped $task: no $D4RL_DIR/$task-v2.hdf5 and no SAC actors for $env (set $run_var)" | tee -a "$out.tmp"
      continue
    elif [[ "$task" == *-medium-replay ]] && [ -z "${!run_var:-}" ]; then
      echo "skipped $task: medium-replay needs the SAC run folder (set $run_var)" | tee -a "$out.tmp"
      continue
    fi
    [ -n "${!run_var:-}" ] && extra+=(data.run="${!run_var}")
  fi
  # shellcheck disable=SC2046
  python examples/dynamics/train_dynamics.py -m data.task="$task" data.steps="$(data_steps "$task")" \
    optim.steps="$STEPS" $(common_args | grep -v '^data.steps=') $(n_jobs_arg) \
    hydra.sweep.dir="$RUNS/table4" \
    "${extra[@]}" || { FAILED=1; echo "failed $task: see $RUNS/table4/$task/train_dynamics.log" | tee -a "$out.tmp"; continue; }
  { echo "### $task"; echo; cat "$RUNS/table4/$task/table4.md"; echo; } >> "$out.tmp"
done
mv "$out.tmp" "$out"
cat "$out"
finish
