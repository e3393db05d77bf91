#!/usr/bin/env bash
# Fig. 6: open-loop execution on hopper-medium: DADP-I executing k actions per plan (replanning every k
# steps), score vs seconds per env step. One training (seed 0), one tagged evaluation per k in its
# folder (the jobs run one after the other: the first trains, the others reuse its stages).
#   PRESET=paper bash sota-check/fig6.sh                        -> sota-check/results/fig6_paper.{md,png}
source "$(dirname "$0")/common.sh"
SEEDS=0
KS=${KS:-"1 2 4 8 16"}
RUNS="$RUNS/fig6"
mkdir -p "$RUNS"
# shellcheck disable=SC2016,SC2086
dadp_sweep task=hopper-medium "eval.variants=[dadp-i]" planner.replan_every="$(csv $KS)" \
  'eval.tag=k_${planner.replan_every}'
collect sweep "$RESULTS/fig6_$PRESET.md"
finish
