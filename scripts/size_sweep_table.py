"""Table 1's size sweep from a runs directory or archive: per env and policy, the final reward
of each seed and the means of final and average episodic reward over the seeds given.

Usage: python scripts/size_sweep_table.py RUNS_DIR [SEEDS] [--table1] [--algo ALGO]
(SEEDS as 1,2,3; default: all.) Finished runs of one trainer only (``--algo``, default PPO, Table
1's), so that every size is compared on the same seeds. ``--table1`` (PPO): only the sweep's
sizes (scn-W, mlp-W), the six MuJoCo tasks in the paper's order, SCN widest first then MLP, and a
last column with the paper's Table 1 (best size of each family; final / average episodic
reward), as docs/results/table1-sizes.md shows it.
"""

from __future__ import annotations

import argparse
import statistics
from collections import defaultdict
from pathlib import Path

from scn.experiments.report.labels import family, policy_order, sweep_size, task_name
from scn.experiments.report.load import load_inventory

# the paper's Table 1 (best SCN vs best MLP per environment, PPO, 2M steps), MuJoCo rows:
# task -> family -> (final, average)
PAPER_TABLE1 = {
    "HalfCheetah": {"scn": (3310, 2148), "mlp": (3386, 1693)},
    "Hopper": {"scn": (2479, 1936), "mlp": (2619, 1977)},
    "Walker2d": {"scn": (3761, 2404), "mlp": (3520, 2349)},
    "Swimmer": {"scn": (81, 58), "mlp": (109, 74)},
    "Ant": {"scn": (2977, 1195), "mlp": (2948, 1155)},
    "Humanoid": {"scn": (2222, 979), "mlp": (1078, 674)},
}
TASKS = list(PAPER_TABLE1)


def _cells(root: str, seeds: set[int] | None, algo: str = "ppo") -> dict:
    cells = defaultdict(list)
    for run in load_inventory(Path(root)).finished():
        if run.algo == algo and (seeds is None or run.seed in seeds):
            cells[(run.env_id, run.policy)].append(run)
    for runs in cells.values():
        runs.sort(key=lambda r: r.seed)
    return cells


def _means(runs: list) -> str:
    return (f"{statistics.mean(r.final for r in runs):.0f} | "
            f"{statistics.mean(r.average for r in runs):.0f}")


def main(root: str, seeds: set[int] | None = None, algo: str = "ppo") -> None:
    print("| task | policy | final per seed | mean final | mean average |")
    print("| --- | --- | --- | ---: | ---: |")
    for (env, policy), runs in sorted(_cells(root, seeds, algo).items()):
        finals = " / ".join(f"{r.seed}:{r.final:.0f}" for r in runs)
        print(f"| {env} | {policy} | {finals} | {_means(runs)} |")


def table1(root: str, seeds: set[int] | None = None) -> None:
    """The sweep's sizes on the six tasks beside the paper's Table 1
    (docs/results/table1-sizes.md)."""
    print("| task | policy | final, seeds " + " / ".join(map(str, sorted(seeds or ())))
          + " | mean final | mean average | paper Table 1 (best size) final / average |")
    print("| --- | --- | --- | ---: | ---: | --- |")
    cells = _cells(root, seeds)
    rows = [(TASKS.index(task_name(env)), policy_order(policy), env, policy)
            for env, policy in cells
            if task_name(env) in PAPER_TABLE1 and env == f"{task_name(env)}-v5"
            and sweep_size(policy)]
    for _, _, env, policy in sorted(rows):
        runs = cells[(env, policy)]
        final, average = PAPER_TABLE1[task_name(env)][family(policy)]
        print(f"| {env} | {policy} | {' / '.join(f'{r.final:.0f}' for r in runs)} | "
              f"{_means(runs)} | {final} / {average} |")


def _seed_set(text: str) -> set[int]:
    try:
        return {int(s) for s in text.split(",")}
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds are integers as 1,2,3, got {text!r}") from None


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", help="a runs directory or results archive")
    parser.add_argument("seeds", nargs="?", type=_seed_set, help="e.g. 1,2,3 (default: all)")
    parser.add_argument("--table1", action="store_true", help="results.md's table (PPO)")
    parser.add_argument("--algo", default="ppo", help="the trainer (default: ppo)")
    args = parser.parse_args()
    if args.table1 and args.algo != "ppo":
        parser.error("--table1 is the paper's PPO table: leave out --algo")
    if args.table1:
        table1(args.root, args.seeds)
    else:
        main(args.root, args.seeds, args.algo)
