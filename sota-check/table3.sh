#!/usr/bin/env bash
# Table 3 (ablation): DADP w/o alignment (beta = 0, the `diffuser` variant) vs DADP-F vs DADP-I.
# Every dadp run evaluates all three variants on the same episodes, so this collects the Table 1 / 2
# runs; tasks without results in RUNS are run here first (one sweep over them).
#   PRESET=paper bash sota-check/table3.sh                      -> sota-check/results/table3_paper.md
source "$(dirname "$0")/common.sh"
TASKS=${TASKS:-"halfcheetah-medium-expert hopper-medium-expert walker2d-medium-expert halfcheetah-medium hopper-medium walker2d-medium halfcheetah-medium-replay hopper-medium-replay walker2d-medium-replay"}
missing=()
for task in $TASKS; do
  for seed in $SEEDS; do
    if [ ! -f "$RUNS/$task/seed$seed/results.json" ]; then missing+=("$task"); break; fi
  done
done
if [ "${#missing[@]}" -gt 0 ]; then
  export_sac_runs "${missing[@]}"
  dadp_sweep task="$(csv "${missing[@]}")"
fi
collect table3 "$RESULTS/table3_$PRESET.md"
finish
