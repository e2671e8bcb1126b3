#!/usr/bin/env bash
# The PPO runs behind docs/results/reduced-budget.md: scn-16 and mlp-64 on HalfCheetah-v5 and
# Hopper-v5, 1M steps, seeds 1..3, Baselines ppo2 defaults. Rerunning skips finished runs and
# resumes interrupted ones. Usage: bash scripts/ppo_mujoco_1m.sh [OUT_DIR] [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/ppo-1m}
STEPS=${2:-1000000}
for seed in 1 2 3; do
  for env in HalfCheetah-v5 Hopper-v5; do
    for policy in scn-16 mlp-64; do
      dir="$OUT/$env/ppo/$policy/seed-$seed"
      [ -f "$dir/summary.json" ] && continue
      resume=""
      [ -f "$dir/config.json" ] && resume="--resume"
      .venv/bin/scn train --env "$env" --policy "$policy" --seed "$seed" \
        --total-timesteps "$STEPS" --out "$dir" $resume --no-progress
    done
  done
done
.venv/bin/python scripts/summarize_runs.py "$OUT"
