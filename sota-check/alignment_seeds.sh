#!/usr/bin/env bash
# The alignment options on reported episodes, three training seeds (docs/alignment.md, "Reported").
#   bash sota-check/alignment_seeds.sh      -> $RESULTS/alignment/seed{0,1,2}.json and the pooled table
# Seed 0 is the shipped pretrained:maze2d-umaze bundle (the main job's recipe, training seed 0); seeds
# 1 and 2 train the same recipe (one thread, the same 200k-step dataset) into $RUNS/maze2d-umaze/seed<s>
# unless their checkpoints exist. Every seed's model is evaluated on 50 episodes of eval.seed=1000*s
# (seed 0: the main job's episodes) as each pre-registered row of benchmarks/alignment_options.py,
# with the same sampling noise for every row; rows are skipped when their results exist.
# ROWS overrides the pre-registered rows (names of benchmarks/alignment_options.py's ROWS).
PRESET=cpu
RUNS=${RUNS:-sota-check/runs/alignment}
source "$(dirname "$0")/common.sh"
ROWS=${ROWS:-"diffuser paper final-only-n10-b10 diffuser/inverse-nearest final-only-n50-b10/inverse-nearest"}
mkdir -p "$RESULTS/alignment"
for seed in ${SEEDS}; do
  if [ "$seed" = 0 ]; then
    source=pretrained:maze2d-umaze
  else
    source=$RUNS/maze2d-umaze/seed$seed
    OMP_NUM_THREADS=1 python examples/dadp/dadp.py preset=cpu task=maze2d-umaze seed="$seed" threads=1 \
      eval.seed=$((1000 * seed)) eval.episodes=2 "eval.variants=[diffuser]" eval.check_plans=2 \
      hydra.run.dir="$source"
  fi
  # shellcheck disable=SC2086
  OMP_NUM_THREADS=1 python benchmarks/alignment_options.py --source "$source" --episodes 50 \
    --seed $((1000 * seed)) --threads 1 --rows $ROWS --out "$RESULTS/alignment/seed$seed.json"
done
paths=()
for seed in ${SEEDS}; do paths+=("$RESULTS/alignment/seed$seed.json"); done
python benchmarks/alignment_options.py --pool "${paths[@]}" | tee "$RESULTS/alignment/pooled.md"
# the execution pair: the aligned inverse-rule row against the unaligned planner executed alike
python benchmarks/alignment_options.py --pool "${paths[@]}" --reference diffuser/inverse-nearest \
  | tee "$RESULTS/alignment/pooled_inverse.md"
