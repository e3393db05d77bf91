#!/usr/bin/env bash
# CPU mini version of Table 3 (the ablation) on MuJoCo locomotion: DADP w/o alignment (`diffuser`),
# DADP-F and DADP-I on hopper-medium (TASK) at full length (1000-step episodes), for SEEDS, and IQL,
# TD3+BC and BC (ALGOS) for the same seeds on the same data and the same episodes (evaluation seed
# 1000 * seed, EPISODES each).
# The mini is training seeds 0 and 1 (66 min 7 s on a 2-core CPU from a fresh clone, data generation
# included, measured on 2026-12-18: docs/locomotion.md); the reported table is the same recipe for
# three seeds:
#   SEEDS="0 1 2" JOBS=1 bash sota-check/table3_mini.sh   (about 2 h; docs/locomotion.md)
# Data: the full 1M-step hopper-medium file generated from the shipped SAC actors (DATA_STEPS).
# Recipe: the cpu preset with STEPS diffusion updates, 2000 return-model updates, 5000 updates per VAE;
# the planner replans at every step with 3-step DDIM over 4 J-ranked candidates (chosen against
# closed-loop DDPM on validation episodes: docs/locomotion.md).
# JOBS=2 (the default) runs two jobs at a time at one thread each, 1.5x the work of one job at two
# threads on this machine (benchmarks/bench_jobs.py): the three sweeps start at once and their jobs
# share the machine's two job slots in one queue (the planners first, then each baseline as a slot
# frees; common.sh); JOBS=1 runs everything in order at the apps' 2 threads.
#   bash sota-check/table3_mini.sh   -> sota-check/results/mini_loco_table3.md, mini_loco_table2.md, mini_loco_seeds.md
#   TASK=halfcheetah-medium SEEDS="0 1 2" STEPS=4000 bash sota-check/table3_mini.sh   (the second env)
PRESET=cpu
SEEDS=${SEEDS:-"0 1"}
TASK=${TASK:-hopper-medium}
RUNS=${RUNS:-sota-check/runs/mini_loco}
STEPS=${STEPS:-8000}
JOBS=${JOBS:-2}
EPISODES=${EPISODES:-10}
DATA_STEPS=${DATA_STEPS:-1000000}
ALGOS=${ALGOS-iql td3bc bc}
source "$(dirname "$0")/common.sh"
dadp_sweep task="$TASK" diffusion.steps="$STEPS" return_model.steps=2000 dynamics.steps=5000 \
  eval.episodes="$EPISODES" planner.sampler=ddim planner.num_sample_steps=3 planner.replan_every=1
algos=()
for algo in $ALGOS; do if [ "$algo" != bc ]; then algos+=("$algo"); fi; done
if [ "${#algos[@]}" -gt 0 ]; then
  baseline_sweep task="$TASK" algo="$(csv "${algos[@]}")" optim.steps=8000 eval.episodes="$EPISODES"
fi
if [[ " $ALGOS " == *" bc "* ]]; then
  baseline_sweep task="$TASK" algo=bc optim.steps=5000 eval.episodes="$EPISODES"
fi
collect table3 "$RESULTS/mini_loco_table3.md"
collect table2 "$RESULTS/mini_loco_table2.md"
collect seeds "$RESULTS/mini_loco_seeds.md"
finish
