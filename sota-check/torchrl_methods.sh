#!/usr/bin/env bash
# TorchRL 0.15's own methods beside DADP and the other baselines: TorchRL's diffusion policy
# (DiffusionActor + DiffusionBCLoss), Flow Q-Learning (FQLLoss) and, on the mazes, CEM
# (CEMPlanner over the forward VAE, beside MPPI), each with its paper's / TorchRL's settings
# (examples/baselines/algo/*.yaml; nothing tuned), for SEEDS (default three training seeds), one
# job after the other at the app's two threads, at the budget of the minis' MLP baselines (8000
# updates; the planners' forward VAE 3000):
#   TASK=maze2d-umaze (default): mini.sh's data and episodes (the 200k-step file of data.seed 0;
#     eval.seed 1000 * seed, 20 episodes)  -> sota-check/results/torchrl_maze2d-umaze.md
#   TASK=hopper-medium: table3_mini.sh's (the 1M-step file; 10 full-length episodes, eval.seed
#     1000 * seed)                          -> sota-check/results/torchrl_hopper-medium.md
PRESET=cpu
SEEDS=${SEEDS:-"0 1 2"}
TASK=${TASK:-maze2d-umaze}
RUNS=${RUNS:-sota-check/runs/torchrl}
STEPS=${STEPS:-8000}
case "$TASK" in
  maze2d-*) ALGOS=${ALGOS:-diffusion_bc fql cem}; EPISODES=${EPISODES:-20}; TABLE=table1 ;;
  *) ALGOS=${ALGOS:-diffusion_bc fql}; EPISODES=${EPISODES:-10}; TABLE=table2
     DATA_STEPS=${DATA_STEPS:-1000000} ;;
esac
source "$(dirname "$0")/common.sh"
for algo in $ALGOS; do
  baseline_sweep task="$TASK" algo="$algo" optim.steps="$STEPS" eval.episodes="$EPISODES"
done
collect "$TABLE" "$RESULTS/torchrl_$TASK.md"
finish
