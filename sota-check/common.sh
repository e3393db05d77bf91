# Shared settings of the sota-check scripts (sourced, not run).
# Every training is a job of a Hydra sweep (`-m`) of one app into $RUNS (hydra.sweep.dir), one folder
# per job (<task>/seed<k>, <task>/<algo>/seed<k>: what collect.py reads), on the launcher LAUNCHER:
#   local           Hydra's joblib launcher (the default). JOBS=1: the sweeps one after the other, each
#                   job after the last at the apps' own threads. JOBS > 1: every sweep of the script
#                   starts at once in the background (its output in $RUNS/logs/sweep<k>-<app>.log),
#                   and their jobs share JOBS job slots of this machine ($RUNS/.slots,
#                   torchrl_dadp.runtime.JobSlots) in one queue, in the script's order (its first
#                   sweep's jobs first), each app at (its CPUs / JOBS) threads: no core waits for a
#                   sweep's last job (SWEEP_PROCS, 8: the most processes a sweep starts at once)
#   slurm           one Slurm job per run (examples/hydra/launcher/slurm.yaml; PARTITION, ACCOUNT);
#                   a preempted or timed-out job is requeued and resumes from its stage checkpoints
#   submitit_local  the Slurm path (submitit) on this machine, every job at once (set THREADS=1)
# PRESET: paper (default, GPU-sized) | cpu; SEEDS: training seeds; RUNS, RESULTS: where runs and
# tables go; DATA_STEPS: the dataset size instead of the preset's (D4RL's at paper, 200k at cpu);
# THREADS: every app's thread count. A failed job does not stop the others: the tables are written
# for the rest, collect.py names it with its log, and the script exits with status 1.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PRESET=${PRESET:-paper}
SEEDS=${SEEDS:-"0 1 2"}
RUNS=${RUNS:-sota-check/runs/$PRESET}
RESULTS=${RESULTS:-sota-check/results}
LAUNCHER=${LAUNCHER:-local}
JOBS=${JOBS:-1}
THREADS=${THREADS:-}
mkdir -p "$RUNS" "$RESULTS"
export MPLBACKEND=Agg
# SLOTS=1: the local launcher with JOBS > 1, where the sweeps share the machine's job slots
SLOTS=0
if [ "$LAUNCHER" = local ] && [ "$JOBS" -gt 1 ]; then SLOTS=1; fi
if [ -n "$THREADS" ]; then export OMP_NUM_THREADS=$THREADS
elif [ "$SLOTS" = 1 ]; then  # the libraries' own thread pools too
  OMP_NUM_THREADS=$(($(nproc 2>/dev/null || getconf _NPROCESSORS_ONLN) / JOBS))
  export OMP_NUM_THREADS=$((OMP_NUM_THREADS > 0 ? OMP_NUM_THREADS : 1))
fi
FAILED=0

# csv A B C -> A,B,C (a Hydra sweep over the values)
csv() { local IFS=,; echo "$*"; }

# the overrides every app call gets: launcher, threads, dataset size
common_args() {
  echo "hydra/launcher=$LAUNCHER"
  case "$LAUNCHER" in
    slurm)
      if [ -n "${PARTITION:-}" ]; then echo "hydra.launcher.partition=$PARTITION"; fi
      if [ -n "${ACCOUNT:-}" ]; then echo "hydra.launcher.account=$ACCOUNT"; fi ;;
  esac
  if [ -n "$THREADS" ]; then echo "threads=$THREADS"; fi
  if [ -n "${DATA_STEPS:-}" ]; then echo "data.steps=$DATA_STEPS"; fi
}

# n_jobs_arg: a sweep in this shell on the local launcher runs JOBS jobs at once
n_jobs_arg() {
  if [ "$LAUNCHER" = local ]; then echo "hydra.launcher.n_jobs=$JOBS"; fi
}

# sweep APP OVERRIDES...: one multirun of APP. On the local launcher with JOBS > 1 it starts in the
# background, its jobs queued for the machine's JOBS job slots behind those of the sweeps before
# it (collect and finish wait for it); else it runs now, in this shell.
SWEEPS=()
SWEEP_LOGS=()
SWEEP_COUNT=0
SWEEP_PROCS=${SWEEP_PROCS:-8}
sweep() {
  local app=$1
  shift
  if [ "$SLOTS" = 1 ]; then
    local jobs log slots
    jobs=$(sweep_size "$@")
    if [ "$jobs" -gt "$SWEEP_PROCS" ]; then jobs=$((SWEEP_PROCS > JOBS ? SWEEP_PROCS : JOBS)); fi
    slots="$(cd "$RUNS" && pwd)/.slots"
    mkdir -p "$RUNS/logs"
    log="$RUNS/logs/sweep$SWEEP_COUNT-$(basename "$app" .py).log"
    echo "sweep $SWEEP_COUNT: $app in $jobs processes, $JOBS at a time (log: $log)" >&2
    if [ "$SWEEP_COUNT" = 0 ]; then rm -f "$slots/registered"; fi
    TORCHRL_DADP_JOB_SLOTS="$slots:$JOBS" TORCHRL_DADP_JOB_PRIORITY=$SWEEP_COUNT \
      python "$app" -m "$@" hydra.launcher.n_jobs="$jobs" > "$log" 2>&1 &
    SWEEPS+=($!)
    SWEEP_LOGS+=("$log")
    queued "$SWEEP_COUNT" "$jobs" "$!" "$slots/registered"
  else
    # shellcheck disable=SC2046
    python "$app" -m "$@" $(n_jobs_arg) || FAILED=1
  fi
  SWEEP_COUNT=$((SWEEP_COUNT + 1))
}

# queued K N PID FILE: wait (at most a minute) until N jobs of sweep K are in the slots' queue (FILE
# has their lines) or its process PID has ended, so that the next sweep's jobs queue behind them.
# Jobs that wait for a run folder another job of their sweep holds queue later (the minute).
queued() {
  local count t=0
  while [ "$t" -lt 120 ] && kill -0 "$3" 2>/dev/null; do
    count=$(grep -c "^$1 " "$4" 2>/dev/null || true)
    if [ "${count:-0}" -ge "$2" ]; then return; fi
    sleep 0.5
    t=$((t + 1))
  done
}

# wait_sweeps: wait for the sweeps started in the background (a failed one sets the status)
wait_sweeps() {
  local i
  for i in "${!SWEEPS[@]}"; do
    if ! wait "${SWEEPS[$i]}"; then
      FAILED=1
      echo "sota-check: a sweep exited non-zero; its log: ${SWEEP_LOGS[$i]}" >&2
    fi
  done
  SWEEPS=()
  SWEEP_LOGS=()
}
# on exit (a failed step, a kill): the sweeps still running, each with the processes below it (a
# joblib worker outlives its launcher killed alone, and would go on training)
kill_tree() {
  local child
  for child in $(pgrep -P "$1" || true); do kill_tree "$child"; done
  kill "$1" 2>/dev/null || true
}
trap 'for pid in "${SWEEPS[@]}"; do kill_tree "$pid"; done' EXIT

# sweep_size OVERRIDES...: how many jobs a sweep over OVERRIDES is (Hydra's basic sweeper)
sweep_size() {
  python - "$@" <<'EOF'
import sys

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser

overrides = OverridesParser.create().parse_overrides(sys.argv[1:])
print(sum(len(batch) for batch in BasicSweeper.split_arguments(overrides, None)))
EOF
}

# dadp_sweep OVERRIDES...: examples/dadp/dadp.py over every seed of SEEDS and every list of
# OVERRIDES (task=a,b: both tasks); each job trains (or reuses its stages) and evaluates diffuser,
# dadp-f and dadp-i on eval.seed = 1000 * seed
dadp_sweep() {
  # shellcheck disable=SC2046,SC2086
  sweep examples/dadp/dadp.py preset="$PRESET" seed="$(csv $SEEDS)" $(common_args) \
    hydra.sweep.dir="$RUNS" "$@"
}

# baseline_sweep OVERRIDES...: examples/baselines/offline.py over SEEDS and OVERRIDES' lists, at the
# preset of DADP's data (cpu's 200k-step files, or the paper's sizes) and the same episodes
baseline_sweep() {
  local preset=cpu
  if [ "$PRESET" = paper ]; then preset=paper; fi
  # shellcheck disable=SC2046,SC2086
  sweep examples/baselines/offline.py preset="$preset" seed="$(csv $SEEDS)" $(common_args) \
    hydra.sweep.dir="$RUNS" "$@"
}

# collect KIND OUT: a table of the runs (collect.py; jobs without results are named in it), once
# the sweeps have ended
collect() {
  wait_sweeps
  python sota-check/collect.py "$1" "$RUNS" "$2"
}

# finish: the script's status: 1 when a job of a sweep failed
finish() {
  wait_sweeps
  if [ "$FAILED" != 0 ]; then echo "sota-check: a job failed (named above and in the tables)" >&2; fi
  exit "$FAILED"
}

# dadp_episodes TASK: how many episodes DADP evaluates on TASK at PRESET (its composed config)
dadp_episodes() {
  python - "$PRESET" "$1" <<'EOF'
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir

sys.path.insert(0, "examples/dadp")
import utils  # noqa: E402

utils.register_planner_schema()  # the planner sections' structured config, as the app does
with initialize_config_dir(str(Path("examples/dadp").resolve()), version_base="1.3"):
    print(compose("config", overrides=[f"preset={sys.argv[1]}", f"task={sys.argv[2]}"]).eval.episodes)
EOF
}

# pretrained:hopper-medium's recipe (sota-check/pretrained.sh; the alignment comparison's models):
# the D4RL-level 1M-step file, 8000 diffusion updates, J and both VAEs, DDIM-3 replanning every step
HOPPER_DATA_STEPS=1000000
HOPPER_RECIPE=(diffusion.steps=8000 return_model.steps=2000 dynamics.steps=5000
  planner.sampler=ddim planner.num_sample_steps=3 planner.replan_every=1)

# dadp TASK SEED [overrides...]: one run (not a sweep) in $RUNS/TASK/seedSEED: a recipe's training
dadp() {
  local task=$1 seed=$2
  shift 2
  # shellcheck disable=SC2046
  python examples/dadp/dadp.py preset="$PRESET" task="$task" seed="$seed" \
    $(if [ -n "$THREADS" ]; then echo "threads=$THREADS"; fi) \
    $(if [ -n "${DATA_STEPS:-}" ]; then echo "data.steps=$DATA_STEPS"; fi) \
    hydra.run.dir="$RUNS/$task/seed$seed" "$@"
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

# export_sac_runs TASK...: SAC_RUN_<Env> for every medium-replay task among TASK... (the task
# configs read their data.run from it; sac_run re-runs SAC where it is not set)
export_sac_runs() {
  declare -A ids=([hopper]=Hopper-v5 [walker2d]=Walker2d-v5 [halfcheetah]=HalfCheetah-v5)
  local task id
  for task in "$@"; do
    case "$task" in
      *-medium-replay)
        id=${ids[${task%%-*}]}
        export "SAC_RUN_${id%%-*}=$(sac_run "$id")" ;;
    esac
  done
}
