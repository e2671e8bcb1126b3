"""A/B of PPO's policy init gains on tuning seeds (100 and above, never reported).

Trains each variant with ``scn sweep`` (1M steps; finished runs are skipped, so a rerun only
prints the table) and prints, per env and policy, each variant's final and average training
return per seed and their means. Variants: ``ppo2`` (both gains 0.01, the default), ``out-1``
(the output layer on hidden units at gain 1: MLP output, SCN's nonlinear stream), ``k-1`` and
``k-0`` (the linear controller K at gain 1, Baselines' ``fc`` default, or 0).

    python scripts/ppo_init_ab.py OUT [--only ENV:POLICY:VARIANT:SEEDS ...] [--table]

``--only`` restricts the grid (seeds as 100-104); ``--table`` trains nothing.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

from scn.experiments.metrics import average_episodic_reward, final_reward
from scn.rundir import read_episodes

BUDGET = 1_000_000
VARIANTS = {
    "ppo2": (),
    "out-1": ("--ppo.init-out-gain", "1.0"),
    "k-1": ("--ppo.init-linear-gain", "1.0"),
    "k-0": ("--ppo.init-linear-gain", "0.0"),
}
# (env, policy, variant, seeds): the grid of docs/results/ppo-scn-gap.md
GRID = [
    ("HalfCheetah-v5", "scn-16", "ppo2", range(100, 108)),
    ("HalfCheetah-v5", "scn-16", "out-1", range(100, 108)),
    ("HalfCheetah-v5", "scn-16", "k-1", range(100, 105)),
    ("HalfCheetah-v5", "scn-16", "k-0", range(100, 103)),
    ("HalfCheetah-v5", "mlp-64", "ppo2", range(100, 103)),
    ("HalfCheetah-v5", "mlp-64", "out-1", range(100, 103)),
    ("Hopper-v5", "scn-16", "ppo2", range(100, 103)),
    ("Hopper-v5", "scn-16", "out-1", range(100, 103)),
    ("Hopper-v5", "scn-16", "k-1", range(100, 103)),
    ("Walker2d-v5", "scn-16", "ppo2", range(100, 103)),
    ("Walker2d-v5", "scn-16", "out-1", range(100, 103)),
]


def parse_only(text: str) -> tuple[str, str, str, range]:
    env, policy, variant, seeds = text.split(":")
    lo, _, hi = seeds.partition("-")
    return env, policy, variant, range(int(lo), int(hi or lo) + 1)


def train(out: Path, env: str, policy: str, variant: str, seeds: range) -> None:
    cmd = ["scn", "sweep", "--envs", env, "--policies", policy, "--seeds",
           *map(str, seeds), "--budget", str(BUDGET), "--workers", "2",
           "--out", str(out / variant), "--name", f"init-ab-{variant}", *VARIANTS[variant]]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def row(run: Path) -> tuple[float, float] | None:
    if not (run / "summary.json").is_file():
        return None
    _, returns = read_episodes(run)
    return final_reward(returns), average_episodic_reward(returns)


def table(out: Path, grid) -> None:
    print(f"| env | policy | variant | final per seed at {BUDGET:,} | mean final | mean average |")
    print("| --- | --- | --- | --- | ---: | ---: |")
    for env, policy, variant, seeds in grid:
        runs = {s: row(out / variant / env / "ppo" / policy / f"seed-{s}") for s in seeds}
        done = {s: r for s, r in runs.items() if r is not None}
        if not done:
            continue
        finals = " ".join(f"{s}:{r[0]:.0f}" for s, r in done.items())
        print(f"| {env} | {policy} | {variant} | {finals} | "
              f"{statistics.mean(r[0] for r in done.values()):.0f} | "
              f"{statistics.mean(r[1] for r in done.values()):.0f} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--only", nargs="*", type=parse_only)
    ap.add_argument("--table", action="store_true", help="train nothing, print the table")
    args = ap.parse_args()
    grid = args.only or GRID
    if not args.table:
        for cell in grid:
            train(args.out, *cell)
    table(args.out, grid)
    return 0


if __name__ == "__main__":
    sys.exit(main())
