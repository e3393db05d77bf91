#!/usr/bin/env bash
# Table 2: MuJoCo {HalfCheetah, Hopper, Walker2d} x {medium-expert, medium, medium-replay}:
# Diffuser, DADP-F, DADP-I over SEEDS, and TorchRL's CQL and IQL on the same data and episodes.
# Data is generated from the shipped SAC actors; medium-replay needs the SAC run's buffer, which
# `dadp` / `baseline` (common.sh) get from sac_run: the shipped SAC run re-run once per env up to
# its medium frames (or SAC_RUN_<Env>, e.g. SAC_RUN_Hopper=outputs/sac/Hopper-v5/seed0, your own).
#   PRESET=paper bash sota-check/table2.sh                      -> sota-check/results/table2_paper.md
source "$(dirname "$0")/common.sh"
for env in hopper walker2d halfcheetah; do
  for level in medium-expert medium medium-replay; do
    task=$env-$level
    for seed in $SEEDS; do dadp "$task" "$seed"; done
    for algo in cql iql; do for seed in $SEEDS; do baseline "$task" "$algo" "$seed"; done; done
  done
done
python sota-check/collect.py table2 "$RUNS" "$RESULTS/table2_$PRESET.md"
