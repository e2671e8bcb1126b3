#!/usr/bin/env bash
# The reduced-budget reproduction of the paper's experiment sets 1-4 on HalfCheetah-v5 and Hopper-v5
# recorded in docs/results/reduced-budget.md: PPO 250k steps, ES 400k steps, seeds 1-3 (the paper:
# 2M steps, seeds 1-5). All sets share one runs directory, so runs they have in common are trained
# once. Rerunning skips finished runs and resumes interrupted ones.
set -euo pipefail
OUT=${1:-runs/paper-reduced}
SCN=${SCN:-.venv/bin/scn}
COMMON=(--envs HalfCheetah-v5,Hopper-v5 --seeds 1,2,3 --out "$OUT" --workers 2 --no-report)
PPO=(--algos ppo --budget 250000)
ES=(--algos es --budget 400000)
$SCN experiment run scn-vs-mlp "${COMMON[@]}" "${PPO[@]}"
$SCN experiment run scn-vs-mlp "${COMMON[@]}" "${ES[@]}"
$SCN experiment run learned-structure "${COMMON[@]}" "${PPO[@]}"
$SCN experiment run learned-structure "${COMMON[@]}" "${ES[@]}"
$SCN experiment run ablation "${COMMON[@]}" "${PPO[@]}"
$SCN experiment run robustness "${COMMON[@]}" "${PPO[@]}"
$SCN report "$OUT" --out docs/experiments/reduced
