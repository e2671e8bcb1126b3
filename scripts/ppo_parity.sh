#!/usr/bin/env bash
# Our PPO MLP-64 at 1M steps, seed 1, with Baselines' time-limit semantics (truncation treated
# as termination, the default) and with --ppo.bootstrap-truncation (SB3's), on HalfCheetah-v5
# and Hopper-v5: the PPO parity table of docs/results/trainers.md. Usage: scripts/ppo_parity.sh OUT
set -euo pipefail
out=${1:?usage: scripts/ppo_parity.sh OUT}
for env in HalfCheetah-v5 Hopper-v5; do
  for variant in baselines bootstrap; do
    flag=(); [ "$variant" = bootstrap ] && flag=(--ppo.bootstrap-truncation)
    [ -f "$out/$env/$variant/summary.json" ] && continue
    python -m scn.cli train --algo ppo --env "$env" --policy mlp-64 --seed 1 \
      --total-timesteps 1000000 "${flag[@]}" --no-progress --out "$out/$env/$variant" \
      $([ -d "$out/$env/$variant" ] && echo --resume)
  done
done
for env in HalfCheetah-v5 Hopper-v5; do
  for variant in baselines bootstrap; do
    python - "$out/$env/$variant/summary.json" "$env" "$variant" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(f"{sys.argv[2]:<16} {sys.argv[3]:<10} final {s['final_reward']:8.1f}  "
      f"average {s['average_episodic_reward']:8.1f}")
PY
  done
done
