#!/usr/bin/env bash
# CPU mini version of Table 1 (U-Maze row) and Table 3 (the ablation on U-Maze), <= 60 min on 2 cores:
# the main job's recipe (examples/dadp/dadp.py, preset=cpu) at a shorter per-seed budget for each of
# SEEDS (default three training seeds), with the score-vs-updates curve of the three variants, and
# the TorchRL baselines (TD3+BC, IQL, BC, MPPI, CQL) for the same seeds on the same 200k-step dataset
# and the same episodes (evaluation seed 1000 * seed, 20 episodes each).
#   bash sota-check/mini.sh   -> sota-check/results/mini_table1.md, mini_table3.md, mini_curve.md/.png
PRESET=cpu
SEEDS=${SEEDS:-"0 1 2"}
RUNS=${RUNS:-sota-check/runs/mini}
STEPS=${STEPS:-4000}
source "$(dirname "$0")/common.sh"
for seed in $SEEDS; do
  dadp maze2d-umaze "$seed" diffusion.steps="$STEPS" dynamics.steps=5000 eval.episodes=20 \
    eval.every=$((STEPS / 2)) eval.every_episodes=10
done
for seed in $SEEDS; do
  for algo in ${ALGOS:-td3bc iql bc mppi cql}; do
    case "$algo" in
      cql) baseline maze2d-umaze cql "$seed" optim.steps=2000 eval.episodes=20 ;;  # a CQL step costs ~4 IQL steps
      bc) baseline maze2d-umaze bc "$seed" optim.steps=5000 eval.episodes=20 ;;
      *) baseline maze2d-umaze "$algo" "$seed" optim.steps=8000 eval.episodes=20 ;;
    esac
  done
done
python sota-check/collect.py table1 "$RUNS" "$RESULTS/mini_table1.md"
python sota-check/collect.py table3 "$RUNS" "$RESULTS/mini_table3.md"
python sota-check/collect.py curve "$RUNS" "$RESULTS/mini_curve.md"
