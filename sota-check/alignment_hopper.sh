#!/usr/bin/env bash
# Hopper-medium at full length: the aligned option chosen on the plans-only measurement against the
# paper's Eq. 19 and against no alignment, three training seeds (docs/alignment.md, "Hopper at full
# length").
#   bash sota-check/alignment_hopper.sh   -> $RESULTS/alignment/hopper/seed<s>-<row>.json, pooled.md
# Every seed trains the recipe of `pretrained:hopper-medium` (sota-check/pretrained.sh: the D4RL-level
# 1M-step file, 8000 diffusion updates, J, both VAEs, one thread) unless its checkpoints exist; seed 0
# is that recipe's own run folder (SEED0). Each model is then evaluated closed loop on 10 full-length
# episodes of eval.seed=1000*s with DDPM-20 (the paper's sampler), one candidate per step (no ranking
# by J: every row keeps J's guidance, lambda 0.9), replanning every step, the same sampling noise in
# every row; the first 400 plans are replayed in the simulator. One results file per seed and row, so
# rows may run in separate processes; rows are skipped when their file exists.
# STAGES: any of "train evaluate pool" (default: all); ROWS: names of benchmarks/alignment_options.py.
PRESET=cpu
RUNS=${RUNS:-sota-check/runs/alignment}
source "$(dirname "$0")/common.sh"
SEED0=${SEED0:-sota-check/runs/pretrained/hopper-medium/seed0}
ROWS=${ROWS:-"loco/diffuser loco/paper loco/final-only-n10-b10"}
STAGES=${STAGES:-"train evaluate pool"}
OUT_DIR=$RESULTS/alignment/hopper
mkdir -p "$OUT_DIR"
has_stage() { [[ " $STAGES " == *" $1 "* ]]; }
source_of() { if [ "$1" = 0 ]; then echo "$SEED0"; else echo "$RUNS/hopper-medium/seed$1"; fi; }
for seed in ${SEEDS}; do
  source=$(source_of "$seed")
  if has_stage train && [ ! -f "$source/checkpoints/planner.json" ]; then
    # the recipe of sota-check/pretrained.sh hopper-medium; its short evaluation only finishes the run
    OMP_NUM_THREADS=1 python examples/dadp/dadp.py preset=cpu task=hopper-medium seed="$seed" threads=1 \
      eval.seed=$((1000 * seed)) data.steps="$HOPPER_DATA_STEPS" "${HOPPER_RECIPE[@]}" eval.episodes=2 \
      "eval.variants=[diffuser]" eval.check_plans=2 hydra.run.dir="$source"
  fi
  if has_stage evaluate; then
    for row in $ROWS; do
      out=$OUT_DIR/seed$seed-${row//\//_}.json
      if [ -f "$out" ]; then continue; fi
      OMP_NUM_THREADS=1 python benchmarks/alignment_options.py --source "$source" --episodes 10 \
        --seed $((1000 * seed)) --threads 1 --check-plans 400 --rows "$row" \
        --sample sampler=ddpm num_sample_steps=null num_candidates=1 --out "$out"
    done
  fi
done
if has_stage pool; then
  paths=()
  for seed in ${SEEDS}; do
    for row in $ROWS; do paths+=("$OUT_DIR/seed$seed-${row//\//_}.json"); done
  done
  python benchmarks/alignment_options.py --pool "${paths[@]}" --reference loco/diffuser \
    | tee "$OUT_DIR/pooled.md"
fi
