"""End-to-end PPO training speed on the driving envs, with what the trained policy scores.

Run: .venv/bin/python benchmarks/driving_ppo_e2e.py [--steps 2000000] [--episodes 100]

Each row is a real ``scn train --algo ppo --backend jax`` subprocess with the driving
experiment's PPO settings (``scn.experiments.sets.DRIVING_PPO``), then ``scn eval`` of the
trained policy over ``--episodes`` episodes. Every (env, policy) trains twice, seed 1 with an
empty JAX compilation cache (a first run on a machine), seed 2 with the cache seed 1 left (any
later run with the same shapes). The reference row is the settings the driving experiment used
before (64 envs x 128 steps, 16 minibatches x 10 epochs, learning rate 3e-4), warm cache.
"whole run": timesteps / wall time of ``summary.json`` (compilation included); "per iteration":
the median of ``progress.csv``'s per-iteration rate. Prints a markdown table for
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from scn.experiments.sets import DRIVING_PPO
from scn.trainers.ppo import PPOConfig

SCN = [sys.executable, "-m", "scn.cli"]
ENVS = ("scn/UnprotectedLeftTurn-v1", "scn/Merge-v1")
REFERENCE = dataclasses.replace(DRIVING_PPO, num_envs=64, num_steps=128, num_minibatches=16,
                                update_epochs=10, learning_rate=3e-4)


def ppo_flags(cfg: PPOConfig) -> list[str]:
    """``--ppo.*`` options for the fields where ``cfg`` differs from the defaults."""
    out = []
    for f in dataclasses.fields(PPOConfig):
        value = getattr(cfg, f.name)
        if value != f.default:
            out += [f"--ppo.{f.name.replace('_', '-')}", str(value)]
    return out


def train_and_eval(env: str, policy: str, seed: int, cfg: PPOConfig, steps: int, episodes: int,
                   out: Path, cache: str) -> dict:
    run = out / f"{env.split('/')[1]}-{policy}-{seed}-{cfg.num_envs}x{cfg.update_epochs}"
    environ = {**os.environ, "JAX_COMPILATION_CACHE_DIR": cache}
    subprocess.run([*SCN, "train", "--algo", "ppo", "--env", env, "--policy", policy, "--seed",
                    str(seed), "--backend", "jax", "--total-timesteps", str(steps), "--out",
                    str(run), "--no-progress", *ppo_flags(cfg)], env=environ, check=True,
                   stdout=subprocess.DEVNULL)
    summary = json.loads((run / "summary.json").read_text())
    with open(run / "progress.csv", newline="") as f:
        per_iteration = statistics.median(float(r["sps"]) for r in csv.DictReader(f))
    row = {"whole": summary["steps_per_second"], "iteration": per_iteration, "eval": ""}
    if episodes:
        res = subprocess.run([*SCN, "eval", str(run), "--episodes", str(episodes), "--seed",
                              "1000", "--json"], env=environ, check=True, capture_output=True,
                             text=True)
        returns = json.loads(res.stdout)["returns"]
        solved = sum(r > 50 for r in returns) / len(returns)
        row["eval"] = f"{statistics.mean(returns):.1f} ({solved:.0%})"
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=2_000_000)
    parser.add_argument("--episodes", type=int, default=100, help="evaluation episodes (0: none)")
    args = parser.parse_args()
    from inference import cpu_model

    print(f"machine: {cpu_model()}, {os.cpu_count()} logical CPUs; {args.steps:,} steps per run")
    print("| settings | env | policy | seed | compilation cache | whole run | per iteration | "
          "eval mean (solved) |")
    print("| --- | --- | --- | ---: | --- | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for env in ENVS:
            for policy in ("scn-16", "mlp-64"):
                cache = tempfile.mkdtemp(dir=tmp)
                for seed, state in ((1, "empty"), (2, "warm")):
                    r = train_and_eval(env, policy, seed, DRIVING_PPO, args.steps,
                                       args.episodes, out, cache)
                    print(f"| driving set | {env} | {policy} | {seed} | {state} | "
                          f"{r['whole']:,.0f} | {r['iteration']:,.0f} | {r['eval']} |",
                          flush=True)
        cache = tempfile.mkdtemp(dir=tmp)
        for seed, state in ((1, "empty"), (2, "warm")):  # seed 1 only fills the cache
            r = train_and_eval(ENVS[0], "scn-16", seed, REFERENCE, args.steps, args.episodes,
                               out, cache)
            if state == "warm":
                print(f"| before (64 x 128, 16 x 10, 3e-4) | {ENVS[0]} | scn-16 | {seed} | "
                      f"{state} | {r['whole']:,.0f} | {r['iteration']:,.0f} | {r['eval']} |")


if __name__ == "__main__":
    main()
