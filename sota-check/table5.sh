#!/usr/bin/env bash
# Table 5: seconds per plan (64 candidates, H = 32, N = 20) of Diffuser, DADP-F, DADP-I with
# HalfCheetah / Hopper / Walker2d dimensions, and the DADP / Diffuser ratios (paper: ~1.05x on a GPU).
#   bash sota-check/table5.sh                                   -> sota-check/results/table5.md
source "$(dirname "$0")/common.sh"
out="$RESULTS/table5.md"
{
  echo "| env | Diffuser s (paper) | DADP-F s (paper) | DADP-I s (paper) | ratio F / I |"
  echo "|---|---|---|---|---|"
} > "$out.tmp"
for env in halfcheetah hopper walker2d; do
  python benchmarks/bench_planner.py --env "$env" --repeats "${REPEATS:-5}" --markdown "$out.tmp"
done
mv "$out.tmp" "$out"
cat "$out"
