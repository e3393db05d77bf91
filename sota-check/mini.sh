#!/usr/bin/env bash
# CPU mini version of Table 1 (U-Maze row) and Table 3 (the ablation on U-Maze), <= 60 min on 2 cores:
# the README main job (examples/dadp/dadp.py, preset=cpu) for SEEDS (default one seed), and the five
# TorchRL baselines (IQL, CQL, TD3+BC, BC, MPPI) on the same 200k-step dataset and the same episodes.
#   bash sota-check/mini.sh                 -> sota-check/results/mini_table1.md, mini_table3.md
PRESET=cpu
SEEDS=${SEEDS:-0}
RUNS=${RUNS:-sota-check/runs/mini}
source "$(dirname "$0")/common.sh"
for seed in $SEEDS; do dadp maze2d-umaze "$seed"; done
for algo in ${ALGOS:-iql cql td3bc bc mppi}; do
  case "$algo" in
    cql) baseline maze2d-umaze cql optim.steps=10000 ;;  # CQL's sampled actions make a step ~4x an IQL step
    *) baseline maze2d-umaze "$algo" ;;
  esac
done
python sota-check/collect.py table1 "$RUNS" "$RESULTS/mini_table1.md"
python sota-check/collect.py table3 "$RUNS" "$RESULTS/mini_table3.md"
