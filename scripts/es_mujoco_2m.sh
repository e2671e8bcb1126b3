#!/usr/bin/env bash
# The ES runs behind docs/results/reduced-budget.md: scn-16 and mlp-64 on HalfCheetah-v5 and
# Hopper-v5, 2M steps, seeds 1..3, population 60 (the paper's 30 workers x 1 mirrored pair), sigma
# 0.1, lr 0.01. Rerunning skips finished runs and resumes interrupted ones.
# Usage: bash scripts/es_mujoco_2m.sh [OUT_DIR] [STEPS] [EXTRA scn train ARGS...]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/es-2m}
STEPS=${2:-2000000}
shift $(( $# > 2 ? 2 : $# ))
for seed in 1 2 3; do
  for env in HalfCheetah-v5 Hopper-v5; do
    for policy in scn-16 mlp-64; do
      dir="$OUT/$env/es/$policy/seed-$seed"
      [ -f "$dir/summary.json" ] && continue
      resume=""
      [ -f "$dir/config.json" ] && resume="--resume"
      .venv/bin/scn train --algo es --env "$env" --policy "$policy" --seed "$seed" \
        --total-timesteps "$STEPS" --out "$dir" $resume --no-progress "$@"
    done
  done
done
.venv/bin/python scripts/summarize_runs.py "$OUT"
