"""How an ES run's population starts and ends: markdown table per (env, policy), mean over seeds.

Usage: python scripts/es_first_generation.py RUNS_DIR [RUNS_DIR ...]
For each finished ES run under the directories (an archive or a runs directory; a run found
twice, in a runs directory and its archive, counts once): the first generation's population
reward (mean over its members' episodes, ``pop_return_mean``) and steps per episode, the steps
per episode over the whole run, and the unperturbed policy's first and last probe
(``theta_return``). At the first generation every member is ``theta_0 +- sigma eps``, so its
numbers say how far the paper's sigma moves each architecture from its near-zero initial actions.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from scn.rundir import PROGRESS, read_log_rows


def run_row(run_dir: Path) -> dict[str, float] | None:
    """The run's start and end numbers (None when it logged no generation)."""
    rows = read_log_rows(run_dir, PROGRESS)
    if not rows:
        return None
    first, last = rows[0], rows[-1]
    return {"gen1_return": float(first["pop_return_mean"]),
            "gen1_length": float(first["timesteps"]) / float(first["episodes"]),
            "run_length": float(last["timesteps"]) / float(last["episodes"]),
            "theta_first": float(first["theta_return"]),
            "theta_last": float(last["theta_return"])}


def main(roots: list[str]) -> None:
    groups: dict[tuple[str, str], dict[int, dict]] = defaultdict(dict)
    for root in roots:
        for path in sorted(Path(root).rglob("summary.json")):
            s = json.loads(path.read_text())
            row = run_row(path.parent) if s["algo"] == "es" else None
            if row is not None:
                groups[(s["env_id"], s["policy"])].setdefault(s["seed"], row)
    print("| env | policy | seeds | generation 1: population reward | generation 1: steps per "
          "episode | whole run: steps per episode | unperturbed probe, first / last |")
    print("| --- | --- | --- | ---: | ---: | ---: | --- |")
    for (env, policy), by_seed in sorted(groups.items()):
        runs = list(by_seed.values())
        mean = {k: np.mean([r[k] for r in runs]) for k in runs[0]}
        seeds = ",".join(str(seed) for seed in sorted(by_seed))
        print(f"| {env} | {policy} | {seeds} | {mean['gen1_return']:.0f} "
              f"| {mean['gen1_length']:.0f} | {mean['run_length']:.0f} "
              f"| {mean['theta_first']:.0f} / {mean['theta_last']:.0f} |")


if __name__ == "__main__":
    main(sys.argv[1:] or ["runs"])
