#!/usr/bin/env bash
# Table 1 (+ Fig. 4): Maze2D and Multi2D, U-Maze / Medium / Large: Diffuser (w/o alignment), DADP-F,
# DADP-I over SEEDS, and TorchRL's IQL and CQL (single-task mazes) on the same data and episodes.
#   PRESET=paper SEEDS="0 1 2" bash sota-check/table1.sh        -> sota-check/results/table1_paper.md
#   LAUNCHER=slurm PARTITION=gpu bash sota-check/table1.sh      (one Slurm job per run)
source "$(dirname "$0")/common.sh"
dadp_sweep task=maze2d-umaze,maze2d-medium,maze2d-large,multi2d-umaze,multi2d-medium,multi2d-large
for task in maze2d-umaze maze2d-medium maze2d-large; do
  baseline_sweep task="$task" algo=iql,cql eval.episodes="$(dadp_episodes "$task")"
done
collect table1 "$RESULTS/table1_$PRESET.md"
finish
