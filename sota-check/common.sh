# Shared settings of the sota-check scripts (sourced, not run).
# PRESET: paper (default, GPU-sized) | cpu; SEEDS: training seeds; RUNS: where run folders go.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PRESET=${PRESET:-paper}
SEEDS=${SEEDS:-"0 1 2"}
RUNS=${RUNS:-sota-check/runs/$PRESET}
RESULTS=${RESULTS:-sota-check/results}
mkdir -p "$RUNS" "$RESULTS"
export MPLBACKEND=Agg

# D4RL dataset sizes (the paper's data); the cpu preset uses 200k steps everywhere.
data_steps() {
  if [ "$PRESET" = cpu ]; then echo 200000; return; fi
  case "$1" in
    *-umaze) echo 1000000 ;;
    *-medium) case "$1" in maze2d-*|multi2d-*) echo 2000000 ;; *) echo 1000000 ;; esac ;;
    *-large) echo 4000000 ;;
    *-medium-expert) echo 2000000 ;;
    *) echo 1000000 ;;
  esac
}

# dadp TASK SEED [overrides...]: train (or reuse) and evaluate diffuser, dadp-f, dadp-i
dadp() {
  local task=$1 seed=$2
  shift 2
  python examples/dadp/dadp.py preset="$PRESET" task="$task" seed="$seed" \
    eval.seed=$((1000 * seed)) data.steps="$(data_steps "$task")" \
    hydra.run.dir="$RUNS/$task/seed$seed" "$@"
}

# baseline TASK ALGO SEED [overrides...]: a TorchRL offline baseline on the same data and the same
# episodes as `dadp TASK SEED` (training seed SEED, evaluation seed 1000 * SEED)
baseline() {
  local task=$1 algo=$2 seed=$3
  shift 3
  python examples/baselines/offline.py task="$task" algo="$algo" seed="$seed" \
    eval.seed=$((1000 * seed)) data.steps="$(data_steps "$task")" \
    hydra.run.dir="$RUNS/$task/$algo/seed$seed" "$@"
}
