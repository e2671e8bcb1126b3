#!/usr/bin/env bash
# CI: the wheel installs and trains with the core dependencies alone, then with one extra
# (mujoco), in a fresh venv outside the repo, with Python warnings turned into errors: a core
# dependency that the dev extra happens to bring along cannot hide here.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$repo/.venv/bin/python" -m pip wheel -q --no-deps -w "$work/dist" "$repo"
python3 -m venv "$work/venv"
pip=("$work/venv/bin/python" -m pip install -q)
wheel=$(ls "$work"/dist/scn-*.whl)
cd "$work"  # not the repo: the installed package, not the source tree
train() {  # ENV: a short PPO run with warnings as errors, into a fresh run directory
  PYTHONWARNINGS=error XDG_CACHE_HOME="$work/cache" "$work/venv/bin/scn" train --env "$1" \
    --total-timesteps 512 --ppo.num-steps 256 --ppo.num-minibatches 4 --ppo.update-epochs 1 \
    --no-progress --out "$work/runs/$1"
}
"${pip[@]}" "$wheel"
train Pendulum-v1
# ACKTR imports kfac-jax (and TensorFlow Probability's JAX substrate) only when it trains
PYTHONWARNINGS=error XDG_CACHE_HOME="$work/cache" "$work/venv/bin/scn" train --algo acktr \
  --env Pendulum-v1 --total-timesteps 600 --acktr.batch-steps 200 --acktr.vf-iters 2 \
  --no-progress --out "$work/runs/acktr"
"${pip[@]}" "$wheel[mujoco]"
train Hopper-v5
echo "wheel: core and [mujoco] install and train"
