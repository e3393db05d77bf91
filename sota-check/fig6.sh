#!/usr/bin/env bash
# Fig. 6: open-loop execution on hopper-medium: DADP-I executing k planned actions per plan,
# score and wall-clock seconds per env step for each k (one training, tagged evaluations).
#   PRESET=paper bash sota-check/fig6.sh                        -> sota-check/results/fig6_paper.{md,png}
source "$(dirname "$0")/common.sh"
KS=${KS:-"1 2 4 8 16"}
RUNS="$RUNS/fig6"
mkdir -p "$RUNS"
for k in $KS; do
  dadp hopper-medium 0 "eval.variants=[dadp-i]" planner.replan_every="$k" eval.tag="k_$k"
done
python sota-check/collect.py sweep "$RUNS" "$RESULTS/fig6_$PRESET.md"
