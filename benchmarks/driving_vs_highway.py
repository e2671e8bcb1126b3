"""Driving env throughput: our JAX envs at 1, 64 and 4096 batched envs, highway-env's
``intersection-v0`` and ``merge-v0`` in the same run (PPO end to end on our envs:
``driving_ppo_e2e.py``).

Run: python benchmarks/driving_vs_highway.py [--seconds 10]
(highway-env is a benchmark-only dependency: pip install -e '.[bench]').

An env step of ours is one 10 Hz simulator update. highway-env's env step is one policy step:
``simulation_frequency / policy_frequency`` simulator updates (15 / 1 by default), so its
simulator-update rate is printed too. Prints a markdown table for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import time

from scn.bench import bench_env

OURS = ("scn/UnprotectedLeftTurn-v1", "scn/Merge-v1")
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="time per highway-env measurement")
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


if __name__ == "__main__":
    main()
