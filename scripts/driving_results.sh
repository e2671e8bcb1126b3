#!/usr/bin/env bash
# The driving results in docs/results.md: SCN-16 vs MLP-64 with ES and PPO on both scenarios
# (2M steps, seeds 1, 2 and 3), each trained policy evaluated over 100 episodes
# (docs/experiments/driving/eval100.csv), the training report, and the pictures in docs/driving/.
set -euo pipefail
OUT=${1:-runs/driving}
SCN=${SCN:-.venv/bin/scn}
PY=${PY:-.venv/bin/python}
$SCN experiment run driving --budget 2000000 --seeds 1 2 3 --out "$OUT" --workers 2 --no-report
for run in "$OUT"/scn_*/*/*/seed-[0-9]; do
  [ -f "$run.eval100.json" ] || $SCN eval "$run" --episodes 100 --seed 1000 --json > "$run.eval100.json"
done
$SCN report "$OUT" --out docs/experiments/driving
$PY - "$OUT" <<'PYEOF'
import csv, glob, json, sys
rows = []
for f in sorted(glob.glob(f"{sys.argv[1]}/scn_*/*/*/seed-*.eval100.json")):
    d, algo = json.load(open(f)), f.split("/")[-3]
    seed = int(f.split("/")[-1].split(".")[0].removeprefix("seed-"))
    r = d["returns"]
    rows.append({"env_id": d["env_id"], "algo": algo, "policy": d["policy"], "seed": seed,
                 "episodes": d["episodes"], "mean_return": round(d["mean_return"], 2),
                 "std_return": round(d["std_return"], 2),
                 "solved_fraction": sum(x > 50 for x in r) / len(r)})
with open("docs/experiments/driving/eval100.csv", "w", newline="") as fh:
    w = csv.DictWriter(fh, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
PYEOF
mkdir -p docs/driving
$SCN render "$OUT/scn_UnprotectedLeftTurn-v1/es/scn-16/seed-1" --seed 4 --out docs/driving/left-turn-es-scn16.gif
$SCN render "$OUT/scn_UnprotectedLeftTurn-v1/es/scn-16/seed-1" --seed 4 --out docs/driving/left-turn-es-scn16.png
$SCN render "$OUT/scn_Merge-v1/ppo/mlp-64/seed-1" --seed 1 --out docs/driving/merge-ppo-mlp64.gif
$SCN render "$OUT/scn_Merge-v1/ppo/mlp-64/seed-1" --seed 1 --out docs/driving/merge-ppo-mlp64.png
$SCN render --env scn/UnprotectedLeftTurn-v1 --random --seed 4 --out docs/driving/left-turn-random.png
