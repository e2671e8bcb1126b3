"""ES training speed against the bare simulator, and against the number of worker processes.

Run: .venv/bin/python benchmarks/es_speed.py [--generations 4] [--workers 1 2]
HalfCheetah-v5, scn-16, population 60 (the paper's 30 workers x 1 mirrored pair), 1000-step
episodes, so one generation is 60,000 env steps. Reports steady-state ES steps/s (generations
after the first; each includes the unperturbed-policy episode and the update) for the serial
evaluator and for the process evaluator with each worker count, and the bare simulator rate
(random actions) measured in the same run. A MuJoCo step's cost depends on the state (contacts),
so the serial run also reports the share of its wall time spent inside ``env.step`` itself (the
part of ES that is the simulator, whatever the policies do), and the bare simulator is also
timed replaying the ES members' own episodes (same reset seeds, same actions) of the run's last
generation: the simulator's rate on the states ES visits.
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time
from typing import ClassVar

import gymnasium as gym
import numpy as np

from ppo_vs_sb3 import bare_simulator
from scn.trainers import RunSpec, train
from scn.trainers.es import ESConfig

ENV = "HalfCheetah-v5"


class TimedEnv:
    """Delegates to an env, adds up the seconds spent in its ``step`` and records every
    episode's reset seed and actions (``episodes``, oldest first)."""

    total = 0.0
    episodes: ClassVar[list[tuple[int, list]]] = []

    def __init__(self, env):
        self.env = env

    def reset(self, *, seed=None, options=None):
        TimedEnv.episodes.append((seed, []))
        self._actions = TimedEnv.episodes[-1][1]
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self._actions.append(np.array(action))
        start = time.perf_counter()
        out = self.env.step(action)
        TimedEnv.total += time.perf_counter() - start
        return out

    def __getattr__(self, name):
        return getattr(self.env, name)


def simulator_share(generations: int) -> tuple[float, list[tuple[int, list]]]:
    """Fraction of a serial ES run's steady-state wall time spent inside env.step, and the
    episodes (reset seed, actions) of its last generation's members."""
    from scn.trainers import evaluators

    original = evaluators.make_env
    TimedEnv.episodes = []
    evaluators.make_env = lambda env_id: TimedEnv(original(env_id))
    marks: dict[str, float] = {}

    def after_generation(_info) -> None:
        if not marks:  # steady state: from the end of the first generation on
            marks["start"] = time.perf_counter()
            TimedEnv.total = 0.0

    try:
        with tempfile.TemporaryDirectory() as tmp:
            train(RunSpec(ENV, "scn-16", 1, 60_000 * generations, checkpoint_every=1000),
                     ESConfig(), os.path.join(tmp, "run"), progress=after_generation)
            share = TimedEnv.total / (time.perf_counter() - marks["start"])
            return share, TimedEnv.episodes[-60:]  # the last generation's 60 members
    finally:
        evaluators.make_env = original


def replayed_simulator(episodes: list[tuple[int, list]]) -> float:
    """Steps/s of ``gym.make(ENV).step`` replaying recorded episodes (resets included)."""
    env = gym.make(ENV)
    steps, elapsed = 0, 0.0
    for seed, actions in episodes:
        start = time.perf_counter()
        env.reset(seed=seed)
        for a in actions:
            env.step(a)
        elapsed += time.perf_counter() - start
        steps += len(actions)
    return steps / elapsed


def es_rate(generations: int, **cfg) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run")
        train(RunSpec(ENV, "scn-16", 1, 60_000 * generations, checkpoint_every=1000),
                 ESConfig(**cfg), out)
        with open(os.path.join(out, "progress.csv"), newline="") as f:
            rows = list(csv.DictReader(f))
    steps = int(rows[-1]["timesteps"]) - int(rows[0]["timesteps"])
    return steps / (float(rows[-1]["wall_s"]) - float(rows[0]["wall_s"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--generations", type=int, default=4)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    print(f"{ENV}, scn-16, population 60; {cores} core(s) available to this process")
    sim = bare_simulator(20000)
    print(f"bare simulator, one process:          {sim:8.0f} steps/s")
    serial = es_rate(args.generations)
    print(f"ES serial evaluator:                  {serial:8.0f} steps/s = {serial / sim:.0%} "
          "of the simulator")
    share, episodes = simulator_share(args.generations)
    print(f"serial ES wall time inside env.step:  {share:8.0%} (generations after the first)")
    replayed = replayed_simulator(episodes)
    print(f"bare simulator replaying the last generation's {len(episodes)} episodes: "
          f"{replayed:8.0f} steps/s; ES serial = {serial / replayed:.0%} of it")
    for k in args.workers:
        rate = es_rate(args.generations, evaluator="process", num_workers=k)
        print(f"ES process evaluator, {k} worker(s):    {rate:8.0f} steps/s = {rate / sim:.0%} "
              f"of one simulator process, {rate / serial:.2f}x serial")


if __name__ == "__main__":
    main()
