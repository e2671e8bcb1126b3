"""Learning curves of PPO runs under a directory, finished or not (``scn report`` plots finished
runs only): one panel per env, one line per run, binned as the report bins them.

Usage: python scripts/plot_bullet_curves.py RUNS_DIR OUT.png [ENV_ID=RANDOM_RETURN ...]
(RUNS_DIR: a runs directory or a results archive)
Each ``ENV_ID=VALUE`` draws a dashed line at a baseline (e.g. the random policy's mean return).
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from scn.experiments.metrics import learning_curve, timestep_grid
from scn.experiments.report.labels import task_name
from scn.rundir import read_episodes

COLOURS = {"scn-16": "tab:blue", "mlp-64": "tab:orange"}


def main(root: str, out: str, baselines: dict[str, float]) -> None:
    runs = defaultdict(list)
    for cfg in sorted(Path(root).rglob("config.json")):
        config = json.loads(cfg.read_text())
        steps, returns = read_episodes(cfg.parent, tolerate_torn_tail=True)
        if len(returns):
            runs[config["env_id"]].append((config["policy"], config["seed"], steps, returns))
    envs = sorted(runs)
    fig, axes = plt.subplots(1, len(envs), figsize=(5.5 * len(envs), 4), squeeze=False)
    for ax, env_id in zip(axes[0], envs, strict=True):
        for policy, seed, steps, returns in sorted(runs[env_id],
                                                   key=lambda r: (r[0] != "scn-16", r[1])):
            edges = timestep_grid(steps[-1], 50)
            ax.plot(edges[1:], learning_curve(steps, returns, edges), lw=1.5,
                    color=COLOURS.get(policy), ls="-" if seed == 1 else "--",
                    label=f"{policy} seed {seed} ({int(steps[-1]):,} steps)")
        if env_id in baselines:
            ax.axhline(baselines[env_id], color="grey", ls=":", label="random policy")
        ax.set_title(task_name(env_id))
        ax.set_xlabel("env steps")
        ax.set_ylabel("training episode return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=100)


if __name__ == "__main__":
    extra = dict(a.split("=", 1) for a in sys.argv[3:])
    main(sys.argv[1], sys.argv[2], {k: float(v) for k, v in extra.items()})
