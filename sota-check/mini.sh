#!/usr/bin/env bash
# CPU mini version of Table 1 (U-Maze row) and Table 3 (the ablation on U-Maze), <= 60 min on 2 cores:
# the main job's recipe (examples/dadp/dadp.py, preset=cpu) at a shorter per-seed budget for each of
# SEEDS (default three training seeds), with the score-vs-updates curve of the three variants, and
# the TorchRL baselines (TD3+BC, IQL, BC, MPPI, CQL; ALGOS) for the same seeds on the same 200k-step
# dataset and the same episodes (evaluation seed 1000 * seed, 20 episodes each). Sweeps of the two
# apps, one job after the other at the apps' two threads (JOBS=1; common.sh for the launchers).
#   bash sota-check/mini.sh   -> sota-check/results/mini_table1.md, mini_table3.md, mini_curve.md/.png
PRESET=cpu
SEEDS=${SEEDS:-"0 1 2"}
RUNS=${RUNS:-sota-check/runs/mini}
STEPS=${STEPS:-4000}
source "$(dirname "$0")/common.sh"
dadp_sweep task=maze2d-umaze diffusion.steps="$STEPS" dynamics.steps=5000 eval.episodes=20 \
  eval.every=$((STEPS / 2)) eval.every_episodes=10
for algo in ${ALGOS:-td3bc iql bc mppi cql}; do
  case "$algo" in  # updates per algorithm: a CQL step costs ~4 IQL steps
    cql) steps=2000 ;;
    bc) steps=5000 ;;
    *) steps=8000 ;;
  esac
  baseline_sweep task=maze2d-umaze algo="$algo" optim.steps="$steps" eval.episodes=20
done
collect table1 "$RESULTS/mini_table1.md"
collect table3 "$RESULTS/mini_table3.md"
collect curve "$RESULTS/mini_curve.md"
finish
