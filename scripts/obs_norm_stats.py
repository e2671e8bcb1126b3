"""What a trained policy's observation normaliser does to a slice of the observation.

Usage: python scripts/obs_norm_stats.py POLICY_FILE [POLICY_FILE ...] [--start 0] [--end N]
       [--value 1.0]

For each ``policy.scn`` (a run's, or an archive's copy): over the observation entries
``[start, end)``, how many have a running variance below 1e-6 (entries that never moved), in
[1e-6, 1e-3), in [1e-3, 0.1) and at least 0.1; and what a raw value of ``--value`` in each entry
becomes after normalisation, ``|value - mean| / std`` with the policy's own std (VecNormalize's
``sqrt(var + 1e-8)`` for PPO and ACKTR, ES's floored one): the median over the entries that moved
and the share of them at or past the policy's clip. A markdown table, one row per policy file.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from scn.errors import ScnError
from scn.policies.params import load_policy
from scn.running_stats import floored_stddev, stddev

BANDS = ((0.0, 1e-6), (1e-6, 1e-3), (1e-3, 0.1), (0.1, np.inf))


def measure(path: str, start: int = 0, end: int | None = None, value: float = 1.0) -> dict:
    policy = load_policy(path)
    if policy.obs_norm is None:
        raise ScnError(f"{path} has no observation normaliser")
    mean = np.asarray(policy.obs_norm.mean, np.float64).ravel()[start:end]
    var = np.asarray(policy.obs_norm.var, np.float64).ravel()[start:end]
    if var.size == 0:
        raise ScnError(f"{path}: no observation entries in [{start}, {end})")
    std = stddev(var) if policy.obs_min_var is None else floored_stddev(var, policy.obs_min_var)
    moved = var >= BANDS[0][1]
    z = np.abs(value - mean[moved]) / std[moved]
    return {"entries": int(var.size), "bands": [int(((var >= lo) & (var < hi)).sum())
                                                 for lo, hi in BANDS],
            "median_z": float(np.median(z)) if z.size else float("nan"),
            "clipped": float((z >= policy.obs_clip).mean()) if z.size else float("nan"),
            "clip": float(policy.obs_clip)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("policies", nargs="+")
    parser.add_argument("--start", type=int, default=0)
    parser.add_argument("--end", type=int, default=None)
    parser.add_argument("--value", type=float, default=1.0)
    args = parser.parse_args(argv)
    print(f"| policy file | entries | var < 1e-6 | 1e-6 - 1e-3 | 1e-3 - 0.1 | >= 0.1 | median "
          f"normalised {args.value:g} | share at the clip |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for path in args.policies:
        try:
            m = measure(path, args.start, args.end, args.value)
        except ScnError as e:
            sys.exit(f"obs_norm_stats: error: {e}")
        bands = " | ".join(str(n) for n in m["bands"])
        print(f"| {path} | {m['entries']} | {bands} | {m['median_z']:.1f} | "
              f"{m['clipped']:.2f} (clip {m['clip']:g}) |")


if __name__ == "__main__":
    main()
