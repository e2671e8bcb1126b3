#!/usr/bin/env bash
# Refresh requirements.lock, the pinned environment scripts/setup.sh installs (docs/usage.md,
# "The lock"): uv resolves pyproject.toml's dependencies and the dev extra for Python 3.11 on
# Linux x86_64, keeping every pin the lock already has unless told to move it:
#   bash scripts/lock.sh                                  # add / drop what pyproject.toml changed
#   bash scripts/lock.sh --upgrade-package mujoco==4.2.0  # move one pin (or to the newest: no ==)
#   bash scripts/lock.sh --upgrade                        # every pin to its newest release
# uv (pinned here) is installed into a scratch venv unless it is on PATH.
set -euo pipefail
cd "$(dirname "$0")/.."
UV_VERSION=0.13.15
if command -v uv >/dev/null; then
  uv=uv
else
  scratch=$(mktemp -d)
  trap 'rm -rf "$scratch"' EXIT
  python3 -m venv "$scratch/venv"
  "$scratch/venv/bin/python" -m pip install -q "uv==$UV_VERSION"
  uv="$scratch/venv/bin/uv"
fi
"$uv" pip compile pyproject.toml --extra dev --python-version 3.11 \
  --python-platform x86_64-unknown-linux-gnu --custom-compile-command "bash scripts/lock.sh" \
  --output-file requirements.lock "$@"
