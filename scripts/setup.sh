#!/usr/bin/env bash
# Create .venv (if missing) and install scn with the test extras at the versions pinned in
# requirements.lock, those the results archive was made with (docs/usage.md,
# "Installing"; bash scripts/lock.sh refreshes it). Idempotent: an existing .venv is moved to
# the pins. PYTHON picks the interpreter of a new .venv (default python3; the lock is for 3.11).
set -euo pipefail
cd "$(dirname "$0")/.."
# System packages of the tests: headless OpenGL for MuJoCo's renderer (EGL on Mesa's software
# device: scn render, --capture-video) and Chromium (the HTML report's browser test). Installed
# with apt-get when missing and we are root; otherwise named.
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri chromium)
missing=()
if command -v dpkg >/dev/null; then
  for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
fi
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    # a failure here must not stop the install of scn itself: only those tests need them
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq "${missing[@]}" >/dev/null; } ||
      echo "setup: apt-get could not install ${missing[*]}: the render and browser tests" \
           "need them" >&2
  else
    echo "setup: the render and browser tests need ${missing[*]} (Debian packages)" >&2
  fi
fi
[ -x .venv/bin/python ] || "${PYTHON:-python3}" -m venv .venv
version=$(.venv/bin/python -c 'import sys; print("%d.%d" % sys.version_info[:2])')
if [ "$version" != 3.11 ]; then
  echo "setup.sh: warning: .venv has Python $version; requirements.lock was resolved for 3.11" \
       "(the archive's): a pin may not install, and numbers may differ" >&2
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.lock
.venv/bin/python -m pip install -q --no-deps -e .
