#!/usr/bin/env bash
# Table 2: MuJoCo HalfCheetah / Hopper / Walker2d x medium-expert / medium / medium-replay: Diffuser,
# DADP-F, DADP-I over SEEDS and TorchRL's CQL and IQL on the same data and episodes.
# medium-replay data is a SAC run's replay buffer: SAC_RUN_<Env>, or the shipped SAC run re-run.
#   PRESET=paper SEEDS="0 1 2" bash sota-check/table2.sh        -> sota-check/results/table2_paper.md
source "$(dirname "$0")/common.sh"
tasks=()
for env in hopper walker2d halfcheetah; do
  for level in medium-expert medium medium-replay; do tasks+=("$env-$level"); done
done
export_sac_runs "${tasks[@]}"
dadp_sweep task="$(csv "${tasks[@]}")"
for task in "${tasks[@]}"; do
  baseline_sweep task="$task" algo=cql,iql eval.episodes="$(dadp_episodes "$task")"
done
collect table2 "$RESULTS/table2_$PRESET.md"
finish
