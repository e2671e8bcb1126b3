#!/usr/bin/env bash
# The driving results in docs/results/driving.md: SCN-16 vs MLP-64 with ES and PPO on both scenarios
# (v1 envs, 2M steps, the paper's seeds 1-5; each cell's five seeds train as one XLA program),
# each trained policy evaluated over 100 episodes (deterministic; PPO also --stochastic), the
# table (docs/experiments/driving/eval100-v1.csv) and the pictures in docs/driving/.
set -euo pipefail
OUT=${1:-runs/driving}
SCN=${SCN:-.venv/bin/scn}
PY=${PY:-.venv/bin/python}
$SCN experiment run driving --budget 2000000 --seeds 1 2 3 4 5 --out "$OUT" --workers 2 --no-report
for run in "$OUT"/scn_*/*/*/seed-[0-9]; do
  [ -f "$run.eval100.json" ] || $SCN eval "$run" --episodes 100 --seed 1000 --json > "$run.eval100.json"
  case "$run" in */ppo/*)
    [ -f "$run.eval100-stochastic.json" ] || $SCN eval "$run" --episodes 100 --seed 1000 --stochastic --json > "$run.eval100-stochastic.json";;
  esac
done
$SCN report "$OUT" --out docs/experiments/driving-v1
$PY scripts/driving_table.py "$OUT" docs/experiments/driving/eval100-v1.csv
mkdir -p docs/driving
# docs/driving/left-turn-es-scn16.{gif,png}: ES SCN-16 trained on seed 100 (the tuning runs,
# scn experiment run driving --seeds 100 --envs scn/UnprotectedLeftTurn-v1 --out TUNE):
#   $SCN render TUNE/scn_UnprotectedLeftTurn-v1/es/scn-16/seed-100 --seed 3 --out FILE
# (merge-ppo-mlp64.{gif,png} are of the v0 runs of issue 5.)
$SCN render --env scn/UnprotectedLeftTurn-v1 --random --seed 4 --out docs/driving/left-turn-random.png
