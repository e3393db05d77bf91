#!/usr/bin/env bash
# Fig. 5: sensitivity of DADP-I to lambda (hopper/walker2d/halfcheetah-medium) and beta (-medium-replay).
# One training per task (seed 0), then one tagged evaluation per value in the same run folder.
#   PRESET=paper bash sota-check/fig5.sh                        -> sota-check/results/fig5_paper.{md,png}
source "$(dirname "$0")/common.sh"
LAMBDAS=${LAMBDAS:-"0.01 0.1 0.5 0.9 1.0"}
BETAS=${BETAS:-"0.001 0.01 0.1 1.0"}
ENVS=${ENVS:-"hopper walker2d halfcheetah"}
for env in $ENVS; do
  for lam in $LAMBDAS; do
    dadp "$env-medium" 0 "eval.variants=[dadp-i]" guidance.lam="$lam" eval.tag="lambda_$lam"
  done
  for beta in $BETAS; do
    dadp "$env-medium-replay" 0 "eval.variants=[dadp-i]" guidance.beta="$beta" eval.tag="beta_$beta"
  done
done
python sota-check/collect.py sweep "$RUNS" "$RESULTS/fig5_$PRESET.md"
