#!/usr/bin/env bash
# Table 1 (+ Fig. 4): Maze2D and Multi2D, U-Maze / Medium / Large: Diffuser (w/o alignment), DADP-F,
# DADP-I over SEEDS, and TorchRL's IQL and CQL (single-task mazes) on the same data and episodes.
#   PRESET=paper SEEDS="0 1 2" bash sota-check/table1.sh        -> sota-check/results/table1_paper.md
source "$(dirname "$0")/common.sh"
for task in maze2d-umaze maze2d-medium maze2d-large multi2d-umaze multi2d-medium multi2d-large; do
  for seed in $SEEDS; do dadp "$task" "$seed"; done
  case "$task" in maze2d-*) for algo in iql cql; do for seed in $SEEDS; do baseline "$task" "$algo" "$seed"; done; done ;; esac
done
python sota-check/collect.py table1 "$RUNS" "$RESULTS/table1_$PRESET.md"
