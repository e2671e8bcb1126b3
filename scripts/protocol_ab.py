"""The PPO protocol A/B: SCN against MLP under each protocol, and each policy across protocols.

Usage: python scripts/protocol_ab.py ARCHIVE_A ARCHIVE_B [--scn scn-16] [--mlp mlp-64]
                                     [--metric final|average|curve_average]

ARCHIVE_A and ARCHIVE_B are results archives (or runs directories) of the same PPO cells under two
protocols, e.g. results/scn-vs-mlp (baselines-2019) and results/scn-vs-mlp-ppo2018
(baselines-2018). Prints two markdown tables over the envs both hold finished runs of:

1. per env and archive: SCN and MLP (mean +- sample std over seeds), SCN - MLP with its bootstrap
   95% interval and exact permutation p-value over seeds (``scn.experiments.metrics``);
2. per env and policy: B - A, the protocol's effect on that policy, with the same statistics.

Each archive's runs of a cell must share their settings (the protocol label is read from
config.json); cells with runs of mixed settings are refused.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from scn.experiments import metrics
from scn.experiments.report.load import load_inventory


def _values(root: Path, metric: str) -> tuple[dict[tuple[str, str], dict[int, float]], dict]:
    """``{(env, policy): {seed: value}}`` of the finished PPO runs, and ``{(env, policy):
    protocol}``."""
    values: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    protocols: dict[tuple[str, str], set[str]] = defaultdict(set)
    for r in load_inventory(root).finished():
        if r.algo != "ppo":
            continue
        values[(r.env_id, r.policy)][r.seed] = getattr(r, metric)
        protocols[(r.env_id, r.policy)].add(r.config.get("ppo", {}).get("protocol",
                                                                         "baselines-2019"))
    mixed = {k: v for k, v in protocols.items() if len(v) > 1}
    if mixed:
        raise SystemExit(f"{root}: cells with runs of two protocols: {sorted(mixed)}")
    return values, {k: next(iter(v)) for k, v in protocols.items()}


def _ms(xs: list[float]) -> str:
    m = metrics.mean_std(xs)
    return f"{m.mean:,.0f} +- {m.std:,.0f}"


def _test(x: list[float], y: list[float]) -> str:
    diff = metrics.mean_std(x).mean - metrics.mean_std(y).mean
    low, high = metrics.difference_interval(x, y)
    p = metrics.permutation_p(x, y)
    return f"{diff:+,.0f} | [{low:+,.0f}, {high:+,.0f}] | {'**' if p < 0.05 else ''}{p:.3f}" + (
        "**" if p < 0.05 else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--scn", default="scn-16")
    ap.add_argument("--mlp", default="mlp-64")
    ap.add_argument("--metric", default="final", choices=("final", "average", "curve_average"))
    args = ap.parse_args()
    (va, pa), (vb, pb) = (_values(root, args.metric) for root in (args.a, args.b))
    envs = sorted({e for e, p in va if p == args.scn} & {e for e, p in vb if p == args.scn})
    print(f"metric: {args.metric}\n")
    print("| env | protocol | seeds | SCN | MLP | SCN - MLP | 95% CI | p |")
    print("| --- | --- | --- | ---: | ---: | ---: | --- | ---: |")
    for env in envs:
        for values, protocols in ((va, pa), (vb, pb)):
            s, m = values.get((env, args.scn), {}), values.get((env, args.mlp), {})
            seeds = sorted(set(s) & set(m))
            if not seeds:
                continue
            x, y = [s[k] for k in seeds], [m[k] for k in seeds]
            print(f"| {env} | {protocols[(env, args.scn)]} | {' '.join(map(str, seeds))} | "
                  f"{_ms(x)} | {_ms(y)} | {_test(x, y)} |")
    print("\n| env | policy | B - A | seeds | A | B | B - A | 95% CI | p |")
    print("| --- | --- | --- | --- | ---: | ---: | ---: | --- | ---: |")
    for env in envs:
        for policy in (args.scn, args.mlp):
            a, b = va.get((env, policy), {}), vb.get((env, policy), {})
            seeds = sorted(set(a) & set(b))
            if not seeds:
                continue
            x, y = [b[k] for k in seeds], [a[k] for k in seeds]
            label = f"{pb[(env, policy)]} - {pa[(env, policy)]}"
            print(f"| {env} | {policy} | {label} | {' '.join(map(str, seeds))} | {_ms(y)} | "
                  f"{_ms(x)} | {_test(x, y)} |")


if __name__ == "__main__":
    main()
