#!/usr/bin/env bash
# Table 2: MuJoCo {HalfCheetah, Hopper, Walker2d} x {medium-expert, medium, medium-replay}:
# Diffuser, DADP-F, DADP-I over SEEDS, and TorchRL's CQL and IQL on the same data and episodes.
# Generated data needs SAC actors per env (shipped: Hopper-v5; examples/sac/sac.py trains others)
# and SAC_RUN_<ENV> run folders for medium-replay, e.g. SAC_RUN_Hopper=outputs/sac/Hopper-v5/seed0.
#   PRESET=paper bash sota-check/table2.sh                      -> sota-check/results/table2_paper.md
source "$(dirname "$0")/common.sh"
declare -A ENV_ID=([hopper]=Hopper [walker2d]=Walker2d [halfcheetah]=HalfCheetah)
for env in hopper walker2d halfcheetah; do
  for level in medium-expert medium medium-replay; do
    task=$env-$level
    run_var=SAC_RUN_${ENV_ID[$env]}
    extra=()
    if [ -n "${!run_var:-}" ]; then extra=(data.run="${!run_var}"); fi
    for seed in $SEEDS; do dadp "$task" "$seed" "${extra[@]}"; done
    for algo in cql iql; do for seed in $SEEDS; do baseline "$task" "$algo" "$seed" "${extra[@]}"; done; done
  done
done
python sota-check/collect.py table2 "$RUNS" "$RESULTS/table2_$PRESET.md"
