#!/usr/bin/env bash
# Behaviour check for refactors: four short runs whose summary.json (less wall time and speed)
# and file hashes must not change when code moves. Usage: scripts/golden_runs.sh OUT_DIR
# Prints one line per run: name, sha256 of policy.scn, of episodes.csv, and the summary's
# deterministic fields. Compare two outputs with diff.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: scripts/golden_runs.sh OUT_DIR}
[ ! -e "$out" ] || { echo "golden_runs: $out exists" >&2; exit 2; }
scn=(.venv/bin/scn train --no-progress --checkpoint-every 1)
"${scn[@]}" --algo ppo --env HalfCheetah-v5 --policy scn-16 --seed 1 --total-timesteps 6144 \
  --out "$out/ppo-halfcheetah" > /dev/null
"${scn[@]}" --algo ppo --env scn/Merge-v1 --backend jax --policy scn-16 --seed 1 \
  --total-timesteps 8192 --ppo.num-envs 32 --ppo.num-steps 64 --ppo.num-minibatches 4 \
  --out "$out/ppo-merge-jax" > /dev/null
"${scn[@]}" --algo es --env Hopper-v5 --policy scn-16 --seed 1 --total-timesteps 3000 \
  --es.population 8 --es.evaluator serial --out "$out/es-hopper-serial" > /dev/null
"${scn[@]}" --algo es --env scn/UnprotectedLeftTurn-v1 --policy mlp-64 --seed 1 \
  --total-timesteps 6000 --es.population 16 --backend jax --out "$out/es-leftturn-jax" \
  > /dev/null
for run in ppo-halfcheetah ppo-merge-jax es-hopper-serial es-leftturn-jax; do
  d="$out/$run"
  .venv/bin/python - "$run" "$d" <<'PY'
import hashlib, json, sys
name, d = sys.argv[1:]
h = lambda p: hashlib.sha256(open(f"{d}/{p}", "rb").read()).hexdigest()[:16]
s = json.load(open(f"{d}/summary.json"))
keep = {k: v for k, v in sorted(s.items()) if k not in ("wall_time_s", "steps_per_second")}
print(name, "policy.scn", h("policy.scn"), "episodes.csv", h("episodes.csv"), json.dumps(keep))
PY
done
