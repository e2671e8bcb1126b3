"""Markdown table of finished runs under a directory: mean +- std across seeds.

Usage: python scripts/summarize_runs.py RUNS_DIR
Groups run directories (summary.json + config.json) by (env, algo, policy). Final reward = mean of
the last 100 training episodes; average = mean over all training episodes (the paper's metrics).
ES runs add their final unperturbed policy's 10-episode return (``theta_eval``), per seed; every
run its final episode length (mean length of the last 100 training episodes), per seed.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from scn.envs import env_spaces
from scn.policies import count_params, make_policy
from scn.rundir import EPISODES, read_log_rows


def final_length(run_dir: Path) -> float:
    """Mean length of the run's last 100 training episodes (NaN when it logged none)."""
    lengths = [float(row["length"]) for row in read_log_rows(run_dir, EPISODES)[-100:]]
    return float(np.mean(lengths)) if lengths else float("nan")


def main(root: str) -> None:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for path in sorted(Path(root).rglob("summary.json")):
        s = json.loads(path.read_text())
        s["final_length"] = final_length(path.parent)
        groups[(s["env_id"], s["algo"], s["policy"])].append(s)
    print("| env | algo | policy | params | seeds | final reward | average episodic reward "
          "| steps/s | theta_eval per seed | final length per seed |")
    print("| --- | --- | --- | ---: | --- | ---: | ---: | ---: | --- | --- |")
    for (env, algo, policy), runs in sorted(groups.items()):
        n = count_params(make_policy(policy, algo, *env_spaces(env)))
        final = np.array([r["final_reward"] for r in runs])
        avg = np.array([r["average_episodic_reward"] for r in runs])
        sps = np.mean([r["steps_per_second"] for r in runs])
        runs = sorted(runs, key=lambda r: r["seed"])
        seeds = ",".join(str(r["seed"]) for r in runs)
        theta = " / ".join(f"{r['theta_eval']['mean']:.0f}" for r in runs if "theta_eval" in r)
        lengths = " / ".join(f"{r['final_length']:.0f}" for r in runs)
        print(f"| {env} | {algo} | {policy} | {n.network} (+{n.log_std}) | {seeds} "
              f"| {final.mean():.0f} +- {final.std():.0f} | {avg.mean():.0f} +- {avg.std():.0f} "
              f"| {sps:.0f} | {theta} | {lengths} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs")
