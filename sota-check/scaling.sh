#!/usr/bin/env bash
# The compute curve on U-Maze (docs/scaling.md): the main job's recipe (preset=cpu, task=maze2d-umaze)
# trained once per arm to STEPS diffusion updates, the EMA model kept at the geometric update counts
# SNAPSHOTS (checkpoints/snapshots/, diffusion.snapshots), one arm per horizon of HORIZONS, each a job
# of one sweep into $RUNS/H<horizon>/seed<seed>. Then benchmarks/scaling.py measures every snapshot:
# the probes without episodes (held-out windows of another generated dataset) and, with episodes, the
# execution rules and the alignment on the validation seed and on the reported seed fixed in advance
# (VALIDATION_SEED, REPORT_SEED), into $RESULTS/scaling/; the table and the figure from all of them.
#   bash sota-check/scaling.sh                 -> sota-check/results/scaling/{scaling.md,scaling.png,*.json}
#   STEP=train bash sota-check/scaling.sh      the sweep alone; STEP=evaluate: the measurements alone
# A training option's arm beside the paper's: OPTIONS (overrides of every job) and TAG (its folders'
# and files' suffix), e.g. OPTIONS="diffusion.start_relative=true" TAG=-relative HORIZONS=128.
# Jobs and measurements are resumable: a finished stage, snapshot or measurement is skipped.
PRESET=cpu
SEEDS=${SEEDS:-0}
RUNS=${RUNS:-sota-check/runs/scaling}
STEPS=${STEPS:-64000}
SNAPSHOTS=${SNAPSHOTS:-"2000 4000 8000 16000 32000 64000"}
HORIZONS=${HORIZONS:-"128 64"}
VALIDATION_SEED=${VALIDATION_SEED:-100}
REPORT_SEED=${REPORT_SEED:-0}
EPISODES=${EPISODES:-50}
STEP=${STEP:-all}
OPTIONS=${OPTIONS:-}
TAG=${TAG:-}
source "$(dirname "$0")/common.sh"
if [ "$STEP" != evaluate ]; then
  # the app's own evaluation is a 2-episode smoke check: every point is measured below
  # shellcheck disable=SC2016,SC2086
  dadp_sweep task=maze2d-umaze data.horizon="$(csv $HORIZONS)" diffusion.steps="$STEPS" \
    "diffusion.snapshots=[$(csv $SNAPSHOTS)]" eval.episodes=2 "eval.variants=[diffuser]" \
    eval.check_plans=2 "hydra.sweep.subdir=H\${data.horizon}$TAG/seed\${seed}" $OPTIONS
  wait_sweeps
fi
if [ "$STEP" != train ]; then
  mkdir -p "$RESULTS/scaling"
  measured=()
  for seed in $SEEDS; do
    for h in $HORIZONS; do
      python benchmarks/scaling.py measure "$RUNS/H$h$TAG/seed$seed" \
        --out "$RESULTS/scaling/H$h$TAG-seed$seed.json" --validation-seed "$VALIDATION_SEED" \
        --report-seed "$REPORT_SEED" --episodes "$EPISODES" || FAILED=1
      measured+=("$RESULTS/scaling/H$h$TAG-seed$seed.json")
    done
  done
  python benchmarks/scaling.py report "${measured[@]}" --out "$RESULTS/scaling/scaling$TAG.md" \
    || FAILED=1
fi
finish
