"""SCN-16 against MLP-64 under test-time noise, from a report's ``robustness.csv``.

Prints, per env, noise kind and std, both policies' mean return and degradation (100 (R(0) -
R(std)) / |R(0)|, ``scn report``'s definition), then the report's own count of the cells where
SCN-16 degrades less: the comparison docs/results/robustness.md quotes for the paper's Figure 6.

    python scripts/robustness_summary.py REPORT_DIR/robustness.csv
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

from scn.experiments.report.markdown import robustness_tally
from scn.experiments.report.rows import RobustnessRow


def main(path: str) -> None:
    with open(path, newline="") as f:
        rows = [RobustnessRow(r["env_id"], r["algo"], r["policy"], r["noise"],
                              float(r["noise_std"]), int(r["seeds"]), float(r["mean_return"]),
                              float(r["std_return"]), float(r["degradation_percent"]))
                for r in csv.DictReader(f)]
    cells: dict[tuple, dict[str, RobustnessRow]] = defaultdict(dict)
    for r in rows:
        if r.noise_std > 0:
            cells[(r.env_id, r.algo, r.noise, r.noise_std)][r.policy] = r
    print("| env | algo | noise | std | SCN-16 return | SCN-16 degr. % | MLP-64 return "
          "| MLP-64 degr. % |")
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for key in sorted(cells):
        pair = cells[key]
        if {"scn-16", "mlp-64"} <= pair.keys():
            s, m = pair["scn-16"], pair["mlp-64"]
            print(f"| {key[0]} | {key[1]} | {key[2]} | {key[3]:g} | {s.mean_return:.0f} "
                  f"| {s.degradation_percent:.1f} | {m.mean_return:.0f} "
                  f"| {m.degradation_percent:.1f} |")
    print("\n" + robustness_tally([r for r in rows if r.policy in ("scn-16", "mlp-64")]))


if __name__ == "__main__":
    if len(sys.argv) != 2 or not Path(sys.argv[1]).is_file():
        print("usage: python scripts/robustness_summary.py REPORT_DIR/robustness.csv "
              "(the file scn report writes)", file=sys.stderr)
        sys.exit(2)
    main(sys.argv[1])
