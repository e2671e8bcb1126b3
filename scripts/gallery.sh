#!/usr/bin/env bash
# The gallery of docs/results/gallery.md (and the README): SCN-16 and MLP-64, PPO seed 1, from
# the results archives, each playing 5 simulated seconds of its deterministic episode (seed 0)
# as a 240x180 GIF at 10 frames/s. SCN_PYTHON: the interpreter with scn installed.
set -euo pipefail
cd "$(dirname "$0")/.."
scn() { "${SCN_PYTHON:-.venv/bin/python}" -m scn.cli "$@"; }
out=docs/results/gallery
film() {  # RUN_DIR NAME
  scn render "$1" --out "$out/$2.gif" --seconds 5 --size 240 180 --fps 10 --seed 0
}
for env in HalfCheetah Hopper Walker2d; do
  for policy in scn-16 mlp-64; do
    film "results/scn-vs-mlp/$env-v5/ppo/$policy/seed-1" "$env-$policy"
  done
done
scn assets fetch roboschool  # the Atlas robot model
for env in HopperBulletEnv-v0 scn_AtlasForwardWalkBulletEnv-v0; do
  for policy in scn-16 mlp-64; do
    film "results/roboschool-ppo-1m/$env/ppo/$policy/seed-1" "${env#scn_}-$policy"
  done
done
ls -l "$out"
