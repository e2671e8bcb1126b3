"""Whole-grid throughput: several seeds of one driving PPO cell as one XLA program, against one
process per seed, two at a time (the sweep's local executor with --workers 2).

Run: .venv/bin/python benchmarks/driving_seeds_program.py [--steps 2000000] [--seeds 1 2 3 4 5]

Both sides are real ``scn train`` subprocesses with the driving set's PPO settings
(``scn.experiments.sets.DRIVING_PPO``, backend jax): ``scn train --seeds S1 ... --out
.../seed-{seed}`` (``scn.trainers.train_seeds``: one vmapped program per iteration), and one
``scn train --seed S`` per seed, two running at a time. Each side starts with its own empty JAX
compilation cache (the per-process side's later processes reuse what its first ones compiled, as
in a sweep). Throughput: all seeds' env steps over the side's wall time. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from driving_ppo_e2e import ppo_flags
from scn.experiments.sets import DRIVING_PPO

SCN = [sys.executable, "-m", "scn.cli"]


def train(args: list[str], cache: Path) -> None:
    environ = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache)}
    subprocess.run([*SCN, "train", *args], env=environ, check=True, stdout=subprocess.DEVNULL)


def finals(out: Path, seeds: list[int]) -> str:
    values = [json.loads((out / f"seed-{s}" / "summary.json").read_text())["final_reward"]
              for s in seeds]
    return " / ".join(f"{v:.0f}" for v in values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=2_000_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--env", default="scn/UnprotectedLeftTurn-v1")
    parser.add_argument("--policy", default="scn-16")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    from inference import cpu_model

    common = ["--algo", "ppo", "--env", args.env, "--policy", args.policy, "--backend", "jax",
              "--total-timesteps", str(args.steps), "--no-progress", *ppo_flags(DRIVING_PPO)]
    total = args.steps * len(args.seeds)
    print(f"machine: {cpu_model()}, {os.cpu_count()} logical CPUs; {args.env} {args.policy}, "
          f"{len(args.seeds)} seeds x {args.steps:,} steps")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        one = root / "one-program"
        start = time.perf_counter()
        train([*common, "--seeds", *map(str, args.seeds), "--out", str(one / "seed-{seed}")],
              root / "cache-one")
        rows.append(("one program (`scn train --seeds`)", time.perf_counter() - start,
                     finals(one, args.seeds)))
        many = root / "processes"
        start = time.perf_counter()
        with ThreadPoolExecutor(args.workers) as pool:
            list(pool.map(lambda s: train([*common, "--seed", str(s), "--out",
                                           str(many / f"seed-{s}")], root / "cache-many"),
                          args.seeds))
        rows.append((f"{len(args.seeds)} processes, {args.workers} at a time",
                     time.perf_counter() - start, finals(many, args.seeds)))
    print("| how | wall time | whole-grid steps/s | final training reward per seed |")
    print("| --- | ---: | ---: | --- |")
    for how, wall, fin in rows:
        print(f"| {how} | {wall:.0f} s | {total / wall:,.0f} | {fin} |")
    print(f"ratio (one program / processes): {rows[1][1] / rows[0][1]:.2f}x")


if __name__ == "__main__":
    main()
