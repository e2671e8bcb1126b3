"""The driving table of docs/results/driving.md from a runs directory's ``seed-N.eval100*.json``
files.

Run: python scripts/driving_table.py RUNS [CSV]. Prints, per (scenario, algo, policy): each
seed's 100-episode mean return (deterministic; PPO also sampled, ``--stochastic``), the number of
seeds that solve the cell (mean above 50), the mean over the seeds, the mean of the runs' final
training rewards (summary.json, the paper's Table 2 metric) and Table 2's number; writes one CSV
row per evaluation to CSV if given.
"""

from __future__ import annotations

import csv
import glob
import json
import sys
from collections import defaultdict
from pathlib import Path

PAPER = {("UnprotectedLeftTurn", "es"): (93, 76), ("UnprotectedLeftTurn", "ppo"): (138, 102),
         ("Merge", "es"): (95, 81), ("Merge", "ppo"): (101, 88)}  # Table 2, SCN / MLP


def main() -> None:
    root = sys.argv[1]
    rows, cells, finals = [], defaultdict(dict), defaultdict(list)
    for f in sorted(glob.glob(f"{root}/scn_*/*/*/seed-*.eval100*.json")):
        d = json.loads(Path(f).read_text())
        parts = f.split("/")
        algo, seed = parts[-3], int(parts[-1].split(".")[0].removeprefix("seed-"))
        mode = "stochastic" if "stochastic" in f else "deterministic"
        r = d["returns"]
        env = d["env_id"].removeprefix("scn/").split("-v")[0]
        rows.append({"env_id": d["env_id"], "algo": algo, "policy": d["policy"], "seed": seed,
                     "mode": mode, "episodes": d["episodes"],
                     "mean_return": round(d["mean_return"], 2),
                     "std_return": round(d["std_return"], 2),
                     "solved_fraction": sum(x > 50 for x in r) / len(r)})
        cells[(env, algo, d["policy"], mode)][seed] = d["mean_return"]
        run_summary = Path(f.split(".eval100")[0]) / "summary.json"
        if run_summary.is_file() and mode == "deterministic":
            finals[(env, algo, d["policy"])].append(
                json.loads(run_summary.read_text())["final_reward"])
    if len(sys.argv) > 2:
        with open(sys.argv[2], "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    print("| scenario | algo | policy | eval | 100-episode eval mean per seed | seeds solving | "
          "mean | final training reward (mean of seeds) | paper Table 2 (final training "
          "reward) |")
    print("| --- | --- | --- | --- | --- | ---: | ---: | ---: | ---: |")
    for (env, algo, policy, mode), by_seed in sorted(cells.items()):
        vals = [by_seed[s] for s in sorted(by_seed)]
        per = " / ".join(f"{v:.1f}" for v in vals)
        paper = PAPER.get((env, algo), ("", ""))[0 if policy.startswith("scn") else 1]
        fin = finals.get((env, algo, policy), [])
        fin_text = f"{sum(fin) / len(fin):.1f}" if fin and mode == "deterministic" else ""
        print(f"| {env} | {algo.upper()} | {policy} | {mode} | {per} | "
              f"{sum(v > 50 for v in vals)} of {len(vals)} | {sum(vals) / len(vals):.1f} | "
              f"{fin_text} | {paper if mode == 'deterministic' else ''} |")


if __name__ == "__main__":
    main()
