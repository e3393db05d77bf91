#!/usr/bin/env bash
# Wall clock of the main job's diffusion stage in two source trees, interleaved (A, B, A, B), on one
# machine: a refactor's speed check. Each run trains 400 diffusion updates of the main job's preset
# (VAEs cut to 50 updates), then evaluates 2 episodes; the seconds from the start of the diffusion
# stage to the first evaluation line of its dadp.log are printed.
#   bash benchmarks/ab_trees.sh OLD_TREE NEW_TREE [DATA_CACHE]
set -euo pipefail
A=${1:?usage: bash benchmarks/ab_trees.sh OLD_TREE NEW_TREE [DATA_CACHE]}
B=${2:?usage: bash benchmarks/ab_trees.sh OLD_TREE NEW_TREE [DATA_CACHE]}
CACHE=${3:-$(pwd)/datasets}
OUT=$(mktemp -d)
stamp() { date -d "$(grep -a "$1" "$2" | head -1 | cut -c2-24 | tr ',' '.')" +%s.%N; }
for round in 1 2; do
  for tree in "$A" "$B"; do
    dir=$OUT/$(basename "$tree")-$round
    (cd "$tree" && PYTHONPATH=$tree python examples/dadp/dadp.py diffusion.steps=400 dynamics.steps=50 \
      eval.episodes=2 "eval.variants=[diffuser]" eval.check_plans=2 data.cache="$CACHE" \
      hydra.run.dir="$dir" > "$dir.log" 2>&1)
    start=$(stamp "diffusion model: training" "$dir/dadp.log")
    end=$(stamp "evaluation: diffuser" "$dir/dadp.log")
    echo "$tree round $round: $(echo "$end - $start" | bc) s"
  done
done
