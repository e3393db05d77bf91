#!/usr/bin/env bash
# A shipped pretrained planner from scratch: its data, its training run, the bundle and the scores of
# its card (docs/pretrained/NAME.md).
#   bash sota-check/pretrained.sh hopper-medium   -> $RUNS/hopper-medium/seed0, $OUT and its scores
#   OUT=torchrl_dadp/assets/pretrained/hopper-medium.pt bash sota-check/pretrained.sh hopper-medium
# THREADS (common.sh) sets each recipe's thread count: dadp passes it to the app.
# hopper-medium: training seed 0 of `JOBS=1 table3_mini.sh` (docs/locomotion.md's runs), evaluated on
# its 10 reported episodes; the diffusion model is stored 8-bit per channel, the rest half precision.
# maze2d-umaze: the README main job's recipe (docs/alignment.md) at UMAZE_STEPS diffusion updates (one
# thread; 8000, chosen over 16000 on the validation episodes: docs/pretrained/maze2d-umaze.md, whose
# comparison UMAZE_STEPS=16000 reproduces), the EMA model scored on the validation episodes every 8000
# updates and at the end (eval.tag=validation), then on the main job's 50 episodes. The bundle is
# re-scored with the run's thread count.
# maze2d-umaze-32k: the README main job itself (the app's two threads) at UMAZE_STEPS=32000 diffusion
# updates, the point the compute curve's rule picks (docs/scaling.md), the same validation curve every
# 8000 updates and the 50 reported episodes: docs/pretrained/maze2d-umaze-32k.md.
NAME=${1:?usage: bash sota-check/pretrained.sh NAME   (hopper-medium | maze2d-umaze | maze2d-umaze-32k)}
PRESET=cpu
RUNS=${RUNS:-sota-check/runs/pretrained}
source "$(dirname "$0")/common.sh"
OUT=${OUT:-$RESULTS/pretrained/$NAME.pt}
case "$NAME" in
  hopper-medium)
    DATA_STEPS=$HOPPER_DATA_STEPS  # the app's own threads (2) unless THREADS is set, as the minis
    dadp hopper-medium 0 "${HOPPER_RECIPE[@]}" eval.episodes=10
    INT8=(--int8 diffusion) ;;
  maze2d-umaze | maze2d-umaze-32k)
    if [ "$NAME" = maze2d-umaze ]; then
      THREADS=1 && export OMP_NUM_THREADS=1
      STEPS=${UMAZE_STEPS:-8000}
    else  # its own folder beside maze2d-umaze's: $RUNS/maze2d-umaze-32k/maze2d-umaze/seed0
      STEPS=${UMAZE_STEPS:-32000}
      RUNS=$RUNS/$NAME
    fi
    UMAZE=(diffusion.steps="$STEPS" eval.every=8000 eval.every_episodes=20)
    dadp maze2d-umaze 0 "${UMAZE[@]}" eval.seed=100 eval.episodes=20 eval.tag=validation
    dadp maze2d-umaze 0 "${UMAZE[@]}"
    INT8=() ;;
  *) echo "error: no pretrained recipe named $NAME (hopper-medium, maze2d-umaze, maze2d-umaze-32k)" >&2
    exit 2 ;;
esac
FOLDER=$RUNS/${NAME%-32k}/seed0
python -m torchrl_dadp.pretrained export "$FOLDER" "$OUT" "${INT8[@]}" \
  --card "sota-check/pretrained/$NAME.json" --overwrite
OMP_NUM_THREADS=${THREADS:-2} python -m torchrl_dadp.pretrained evaluate "$OUT" --threads "${THREADS:-2}" \
  --json "${OUT%.pt}.scores.json"
