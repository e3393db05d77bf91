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
# JOBS: how many task chains `spawn` runs at once (1: in order, in this shell). THREADS: the threads
# of every DADP and baseline app (threads=, and OMP_NUM_THREADS, which torch reads at import); its
# default is one per job when JOBS > 1, else each app's own.
JOBS=${JOBS:-1}
if [ "$JOBS" -gt 1 ]; then THREADS=${THREADS:-1}; fi
THREADS=${THREADS:-}
if [ -n "$THREADS" ]; then export OMP_NUM_THREADS=$THREADS; fi

# D4RL dataset sizes (the paper's data); the cpu preset uses 200k steps everywhere.
# DATA_STEPS (when set) overrides both.
data_steps() {
  if [ -n "${DATA_STEPS:-}" ]; then echo "$DATA_STEPS"; return; fi
  if [ "$PRESET" = cpu ]; then echo 200000; return; fi
  case "$1" in
    *-umaze) echo 1000000 ;;
    *-medium) case "$1" in maze2d-*|multi2d-*) echo 2000000 ;; *) echo 1000000 ;; esac ;;
    *-large) echo 4000000 ;;
    *-medium-expert) echo 1000000 ;;  # per half (medium, then expert): 2M transitions, as D4RL's
    *) echo 1000000 ;;
  esac
}

# pretrained:hopper-medium's recipe (sota-check/pretrained.sh; the alignment comparison's models):
# the D4RL-level 1M-step file, 8000 diffusion updates, J and both VAEs, DDIM-3 replanning every step
HOPPER_DATA_STEPS=1000000
HOPPER_RECIPE=(diffusion.steps=8000 return_model.steps=2000 dynamics.steps=5000
  planner.sampler=ddim planner.num_sample_steps=3 planner.replan_every=1)

# dadp TASK SEED [overrides...]: train (or reuse) and evaluate diffuser, dadp-f, dadp-i
dadp() {
  local task=$1 seed=$2
  shift 2
  set -- $(replay_run "$task") "$@"
  python examples/dadp/dadp.py preset="$PRESET" task="$task" seed="$seed" \
    eval.seed=$((1000 * seed)) data.steps="$(data_steps "$task")" $(threads_arg) \
    hydra.run.dir="$RUNS/$task/seed$seed" "$@"
}

# threads_arg: "threads=$THREADS" when THREADS is set (nothing otherwise)
threads_arg() {
  if [ -n "$THREADS" ]; then echo "threads=$THREADS"; fi
}

# spawn NAME CMD...: run CMD (a function or command) as one job. JOBS=1: now, in this shell. JOBS > 1:
# in the background once fewer than JOBS run, its output in $RUNS/logs/NAME.log; `join` waits for
# all. A failed job stops the script (its status) at the next spawn or join, and the other jobs with it.
SPAWNED=()
spawn() {
  local name=$1
  shift
  if [ "$JOBS" -le 1 ]; then "$@"; return; fi
  reap $((JOBS - 1))
  mkdir -p "$RUNS/logs"
  echo "spawn: $name (log: $RUNS/logs/$name.log)" >&2
  "$@" > "$RUNS/logs/$name.log" 2>&1 &
  SPAWNED+=($!)
}
join() { reap 0; }
# reap N: wait until at most N spawned jobs run; `wait PID` returns a finished job's status (set -e)
reap() {
  local pid alive
  while :; do
    alive=()
    for pid in "${SPAWNED[@]}"; do
      if kill -0 "$pid" 2>/dev/null; then alive+=("$pid"); else wait "$pid"; fi
    done
    SPAWNED=("${alive[@]}")
    if [ "${#SPAWNED[@]}" -le "$1" ]; then return; fi
    sleep 0.1
  done
}
# on exit (a failed job, Ctrl-C): the jobs still running, with the apps they started
kill_tree() {
  local child
  for child in $(pgrep -P "$1" || true); do kill_tree "$child"; done
  kill "$1" 2>/dev/null || true
}
trap 'for pid in "${SPAWNED[@]}"; do kill_tree "$pid"; done' EXIT

# dadp_episodes TASK: how many episodes `dadp TASK` evaluates (its composed config)
dadp_episodes() {
  python - "$PRESET" "$1" <<'EOF'
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir

with initialize_config_dir(str(Path("examples/dadp").resolve()), version_base="1.3"):
    print(compose("config", overrides=[f"preset={sys.argv[1]}", f"task={sys.argv[2]}"]).eval.episodes)
EOF
}

# baseline TASK ALGO SEED [overrides...]: a TorchRL offline baseline on the same data and the same
# episodes as `dadp TASK SEED` (training seed SEED, evaluation seed 1000 * SEED, as many episodes)
baseline() {
  local task=$1 algo=$2 seed=$3
  shift 3
  set -- $(replay_run "$task") "$@"
  python examples/baselines/offline.py task="$task" algo="$algo" seed="$seed" \
    eval.seed=$((1000 * seed)) eval.episodes="$(dadp_episodes "$task")" \
    data.steps="$(data_steps "$task")" $(threads_arg) hydra.run.dir="$RUNS/$task/$algo/seed$seed" "$@"
}

# sac_run ENV_ID: a SAC run folder holding ENV_ID's medium-replay buffer. $SAC_RUN_<Env> when set;
# else the shipped SAC run re-run (examples/sac/sac.py, seed 0) up to the shipped medium frames,
# once, under $RUNS/sac/ENV_ID (bit-for-bit the shipped buffer: the generator checks its digest).
# A shipped run that was resumed is re-run in the same segments (selection.json's
# medium_replay.resumed_at), each continuing from the last one's state.
sac_run() {
  local env_id=$1 var="SAC_RUN_${1%%-*}"
  if [ -n "${!var:-}" ]; then echo "${!var}"; return; fi
  local dir="$RUNS/sac/$env_id" segments stop resume=false
  segments=$(python -c "import json, sys; from torchrl_dadp.data.generate import sac_assets_dir; \
r = json.loads((sac_assets_dir(sys.argv[1]) / 'selection.json').read_text())['medium_replay']; \
print(*r.get('resumed_at', []), r['frames'])" "$env_id")
  if [ ! -f "$dir/index.json" ] || [ "$(python -c "import json, sys; print(json.load(open(sys.argv[1]))[-1]['frames'])" "$dir/index.json")" -lt "${segments##* }" ]; then
    for stop in $segments; do
      python examples/sac/sac.py env.name="$env_id" collector.total_frames="$stop" \
        checkpoint.resume="$resume" hydra.run.dir="$dir" >&2
      resume=true
    done
  fi
  echo "$dir"
}

# replay_run TASK: "data.run=<folder>" for a locomotion medium-replay task (nothing otherwise)
replay_run() {
  declare -A ids=([hopper]=Hopper-v5 [walker2d]=Walker2d-v5 [halfcheetah]=HalfCheetah-v5)
  case "$1" in
    hopper-medium-replay|walker2d-medium-replay|halfcheetah-medium-replay)
      echo "data.run=$(sac_run "${ids[${1%%-*}]}")" ;;
  esac
}
