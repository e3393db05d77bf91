#!/usr/bin/env bash
# Table 4: held-out (last 10 %) MSE of the forward and inverse dynamics VAEs, Maze2D U / M / L,
# beside the paper's values (examples/dynamics/train_dynamics.py).
#   STEPS=20000 bash sota-check/table4.sh                       -> sota-check/results/table4.md
source "$(dirname "$0")/common.sh"
STEPS=${STEPS:-20000}
out="$RESULTS/table4.md"
: > "$out.tmp"
for maze in umaze medium large; do
  python examples/dynamics/train_dynamics.py data.maze="$maze" data.steps="$(data_steps "maze2d-$maze")" \
    optim.steps="$STEPS" hydra.run.dir="$RUNS/table4/$maze"
  { echo "### maze2d-$maze"; echo; cat "$RUNS/table4/$maze/table4.md"; echo; } >> "$out.tmp"
done
mv "$out.tmp" "$out"
cat "$out"
