#!/usr/bin/env bash
# Fig. 5: sensitivity of DADP-I to lambda (hopper/walker2d/halfcheetah-medium) and beta (-medium-replay).
# One training per task (seed 0), then one tagged evaluation per value in the same run folder: the
# jobs of one task share its folder and run one after the other (the first trains, the others reuse
# its stages), the tasks side by side (JOBS).
#   PRESET=paper bash sota-check/fig5.sh                        -> sota-check/results/fig5_paper.{md,png}
source "$(dirname "$0")/common.sh"
SEEDS=0
LAMBDAS=${LAMBDAS:-"0.01 0.1 0.5 0.9 1.0"}
BETAS=${BETAS:-"0.001 0.01 0.1 1.0"}
ENVS=${ENVS:-"hopper walker2d halfcheetah"}
medium=() replay=()
for env in $ENVS; do medium+=("$env-medium"); replay+=("$env-medium-replay"); done
# shellcheck disable=SC2016,SC2086
dadp_sweep task="$(csv "${medium[@]}")" "eval.variants=[dadp-i]" guidance.lam="$(csv $LAMBDAS)" \
  'eval.tag=lambda_${guidance.lam}'
export_sac_runs "${replay[@]}"
# shellcheck disable=SC2016,SC2086
dadp_sweep task="$(csv "${replay[@]}")" "eval.variants=[dadp-i]" guidance.beta="$(csv $BETAS)" \
  'eval.tag=beta_${guidance.beta}'
collect sweep "$RESULTS/fig5_$PRESET.md"
finish
