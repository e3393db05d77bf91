# Shared settings of the sota-check scripts (sourced, not run).
# Every training is a job of a Hydra sweep (`-m`) of one app into $RUNS (hydra.sweep.dir), one folder
# per job (<task>/seed<k>, <task>/<algo>/seed<k>: what collect.py reads), on the launcher LAUNCHER:
#   local           Hydra's joblib launcher (the default): JOBS jobs at once on this machine, each app
#                   at (its CPUs / JOBS) threads; JOBS=1 runs them one after the other at the apps'
#                   own threads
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
if [ -n "$THREADS" ]; then export OMP_NUM_THREADS=$THREADS; fi
FAILED=0

# csv A B C -> A,B,C (a Hydra sweep over the values)
csv() { local IFS=,; echo "$*"; }

# the overrides every app call gets: launcher, threads, dataset size
common_args() {
  echo "hydra/launcher=$LAUNCHER"
  case "$LAUNCHER" in
    local) echo "hydra.launcher.n_jobs=$JOBS" ;;
    slurm)
      if [ -n "${PARTITION:-}" ]; then echo "hydra.launcher.partition=$PARTITION"; fi
      if [ -n "${ACCOUNT:-}" ]; then echo "hydra.launcher.account=$ACCOUNT"; fi ;;
  esac
  if [ -n "$THREADS" ]; then echo "threads=$THREADS"; fi
  if [ -n "${DATA_STEPS:-}" ]; then echo "data.steps=$DATA_STEPS"; fi
}

# dadp_sweep OVERRIDES...: examples/dadp/dadp.py over every seed of SEEDS and every list of
# OVERRIDES (task=a,b: both tasks); each job trains (or reuses its stages) and evaluates diffuser,
# dadp-f and dadp-i on eval.seed = 1000 * seed
dadp_sweep() {
  # shellcheck disable=SC2046,SC2086
  python examples/dadp/dadp.py -m preset="$PRESET" seed="$(csv $SEEDS)" $(common_args) \
    hydra.sweep.dir="$RUNS" "$@" || FAILED=1
}

# baseline_sweep OVERRIDES...: examples/baselines/offline.py over SEEDS and OVERRIDES' lists, at the
# preset of DADP's data (cpu's 200k-step files, or the paper's sizes) and the same episodes
baseline_sweep() {
  local preset=cpu
  if [ "$PRESET" = paper ]; then preset=paper; fi
  # shellcheck disable=SC2046,SC2086
  python examples/baselines/offline.py -m preset="$preset" seed="$(csv $SEEDS)" $(common_args) \
    hydra.sweep.dir="$RUNS" "$@" || FAILED=1
}

# collect KIND OUT: a table of the runs (collect.py; jobs without results are named in it)
collect() { python sota-check/collect.py "$1" "$RUNS" "$2"; }

# finish: the script's status: 1 when a job of a sweep failed
finish() {
  if [ "$FAILED" != 0 ]; then echo "sota-check: a job failed (named above and in the tables)" >&2; fi
  exit "$FAILED"
}

# dadp_episodes TASK: how many episodes DADP evaluates on TASK at PRESET (its composed config)
dadp_episodes() {
  python - "$PRESET" "$1" <<'EOF'
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir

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
