#!/usr/bin/env bash
# The PPO runs behind docs/results/roboschool.md: scn-16 and mlp-64 on
# HopperBulletEnv-v0 and scn/AtlasForwardWalkBulletEnv-v0, 1M steps, Baselines ppo2 defaults.
# Rerunning skips finished runs and resumes interrupted ones. The Atlas env needs
# 'scn assets fetch roboschool' first.
# Usage: bash scripts/ppo_bullet_1m.sh OUT_DIR "ENV:POLICY:SEED ..." [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/ppo-bullet-1m}
CELLS=${2:-"HopperBulletEnv-v0:scn-16:1 HopperBulletEnv-v0:mlp-64:1 HopperBulletEnv-v0:scn-16:2
HopperBulletEnv-v0:mlp-64:2 scn/AtlasForwardWalkBulletEnv-v0:scn-16:1
scn/AtlasForwardWalkBulletEnv-v0:mlp-64:1 scn/AtlasForwardWalkBulletEnv-v0:scn-16:2
scn/AtlasForwardWalkBulletEnv-v0:mlp-64:2"}
STEPS=${3:-1000000}
PY=${PYTHON:-.venv/bin/python}
for cell in $CELLS; do
  IFS=: read -r env policy seed <<< "$cell"
  dir="$OUT/${env//\//_}/ppo/$policy/seed-$seed"
  [ -f "$dir/summary.json" ] && continue
  resume=""
  [ -f "$dir/config.json" ] && resume="--resume"
  mkdir -p "$(dirname "$dir")"
  "$PY" -m scn.cli train --env "$env" --policy "$policy" --seed "$seed" \
    --total-timesteps "$STEPS" --out "$dir" $resume --no-progress
done
