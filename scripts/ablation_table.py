"""The ablation and learned-structure table of docs/results/ablation.md for one trainer, from a
report's CSVs.

Usage: python scripts/ablation_table.py REPORT_DIR ALGO     (e.g. docs/experiments/paper-budget es)

Per env: how many seeds the ablation's runs and the tests have, the final reward of SCN, Linear and
the ablation MLP (``ablation.csv``, SCN-16's group), and the three learned-structure tests as
subject / reference (percent) from ``learned_structure.csv``; "-" marks a reference the report's
mean percentages leave out (at most ``NEAR_ZERO`` of the env's largest evaluated return). Bold is
added by hand.
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

from scn.experiments.report.markdown import NEAR_ZERO

TESTS = ("SCN-L / Linear", "SCN-N / ablation MLP", "pseudo-SCN / SCN")
ORDER = ("HalfCheetah-v5", "Swimmer-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5", "Humanoid-v5")


def num(x: float) -> str:
    return f"{round(x):,}"  # round: no "-0"


def rows(path: Path, algo: str) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return [r for r in csv.DictReader(f) if r["algo"] == algo]


def table(report: Path, algo: str) -> list[str]:
    final = defaultdict(dict)  # env -> role -> (final mean, seeds)
    for r in rows(report / "ablation.csv", algo):
        if r["group"] == "scn-16":
            final[r["env_id"]][r["role"]] = (float(r["final_mean"]), int(r["seeds"]))
    tests = defaultdict(dict)  # env -> test -> row
    for r in rows(report / "learned_structure.csv", algo):
        tests[r["env_id"]][r["test"]] = r
    out = ["| task | seeds | final reward SCN-16 / Linear / ablation MLP | " + " | ".join(TESTS)
           + " |", "| --- | --- | --- | --- | --- | --- |"]
    for env in sorted(final, key=lambda e: (ORDER.index(e) if e in ORDER else len(ORDER), e)):
        roles, ts = final[env], tests.get(env, {})
        scale = max((abs(float(t[k])) for t in ts.values()
                     for k in ("subject_mean", "reference_mean")), default=0.0)
        seeds = {roles[k][1] for k in ("linear", "ablation-mlp") if k in roles}
        seeds |= {int(t[k]) for t in ts.values() for k in ("subject_seeds", "reference_seeds")}
        finals = " / ".join(num(roles[k][0]) if k in roles else "?"
                            for k in ("scn", "linear", "ablation-mlp"))
        cells = []
        for name in TESTS:
            t = ts.get(name)
            if t is None:
                cells.append("?")
                continue
            ref = float(t["reference_mean"])
            share = f"{round(float(t['percent']))}%" if ref > NEAR_ZERO * scale else "-"
            cells.append(f"{num(float(t['subject_mean']))} / {num(ref)} ({share})")
        n = " / ".join(map(str, sorted(seeds)))
        out.append(f"| {env} | {n} | {finals} | " + " | ".join(cells) + " |")
    return out


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__.split("\n\n")[1])
    print("\n".join(table(Path(sys.argv[1]), sys.argv[2])))
