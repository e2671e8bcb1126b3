"""Driving env throughput: our JAX envs at 1, 64 and 4096 batched envs, highway-env's
``intersection-v0`` and ``merge-v0`` in the same run, and end-to-end PPO training on our envs.

Run: python benchmarks/driving_vs_highway.py [--seconds 10] [--ppo-steps 1000000]
(highway-env is a benchmark-only dependency: pip install -e '.[bench]').

An env step of ours is one 10 Hz simulator update. highway-env's env step is one policy step:
``simulation_frequency / policy_frequency`` simulator updates (15 / 1 by default), so its
simulator-update rate is printed too. Prints a markdown table for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time

from scn.envs.bench import bench_env
from scn.experiments.sets import DRIVING_PPO  # the driving experiment's PPO settings

OURS = ("scn/UnprotectedLeftTurn-v0", "scn/Merge-v0")
HIGHWAY = ("intersection-v0", "merge-v0")


def highway_rate(env_id: str, seconds: float) -> tuple[float, int]:
    """(env steps/s, simulator updates per env step) of a highway-env id, random actions."""
    import gymnasium as gym
    import highway_env

    gym.register_envs(highway_env)
    env = gym.make(env_id)
    cfg = env.unwrapped.config
    per_step = int(cfg["simulation_frequency"] // cfg["policy_frequency"])
    env.reset(seed=0)
    env.action_space.seed(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate, per_step


def ppo_rate(env_id: str, total: int) -> float:
    from scn.trainers.ppo import RunSpec, train_ppo

    out = tempfile.mkdtemp()
    try:
        summary = train_ppo(RunSpec(env_id, "scn-16", 1, total, "jax"),
                            DRIVING_PPO, os.path.join(out, "run"))
        return summary["steps_per_second"]
    finally:
        shutil.rmtree(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="time per highway-env measurement")
    parser.add_argument("--ppo-steps", type=int, default=1_000_000)
    args = parser.parse_args()
    from inference import cpu_model

    print(f"machine: {cpu_model()}, {os.cpu_count()} logical CPUs")
    print("| env | envs | env steps/s | simulator updates/s | vs highway-env (same scenario) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    highway = {ours: highway_rate(theirs, args.seconds) for ours, theirs in
               zip(OURS, HIGHWAY, strict=True)}
    for ours, theirs in zip(OURS, HIGHWAY, strict=True):
        rate, per_step = highway[ours]
        print(f"| highway-env {theirs} | 1 | {rate:,.1f} | {rate * per_step:,.0f} | 1.0x |")
        for n in (1, 64, 4096):
            steps = 3000 if n == 1 else 1000 if n == 64 else 200
            r = bench_env(ours, n, steps).steps_per_second
            print(f"| {ours} | {n} | {r:,.0f} | {r:,.0f} | {r / (rate * per_step):,.0f}x "
                  f"(per simulator update) |")
    for ours in OURS:
        sps = ppo_rate(ours, args.ppo_steps)
        print(f"| PPO scn-16 end to end on {ours} ({DRIVING_PPO.num_envs} envs x "
              f"{DRIVING_PPO.num_steps} steps, {DRIVING_PPO.num_minibatches} minibatches x "
              f"{DRIVING_PPO.update_epochs} epochs) | {DRIVING_PPO.num_envs} | {sps:,.0f} | | |")


if __name__ == "__main__":
    main()
