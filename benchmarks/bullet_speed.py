"""The Roboschool family on PyBullet: bare env step rates, env creation cost, and our PPO and ES
steps/s on HopperBulletEnv-v0 and scn/AtlasForwardWalkBulletEnv-v0 as a fraction of them.

Run: .venv/bin/python benchmarks/bullet_speed.py [--ppo-iterations 6] [--es-steps 30000]
[--bare-seconds 8] [--rounds 8] [--bare-only] (the Atlas env needs ``scn assets fetch
roboschool`` first). Everything runs in this one process,
one after the other. Each rate is given twice: per wall-clock second, and per CPU second of this
process (``time.process_time``, all its threads), which a machine shared with other work
disturbs far less; the ratios are of like with like:

* bare: ``make_env(id).step`` with uniform random actions, resets included (the ceiling), for
  the batched robots (``id``, the default, ``scn.envs.pybullet.batched``) and the per-joint ones
  they replaced (``id@batched=False``), in alternating turns on the same actions, with the new
  to old ratio; and the old step's share of physics (``stepSimulation``), whose inverse bounds
  what any change to the robots' Python side can gain;
* creation: ``make_env(id)`` plus the first ``reset`` (the physics client's connection and the
  robot's loading), median of 5; what an ES worker pays per env it builds;
* PPO: MLP-64 with Baselines ppo2's defaults (1 env, 2048-step iterations), steady state (the
  iterations after the first, which compiles), against the bare rate and against the bare env
  replaying the episodes of PPO's last iteration (same reset seeds, same actions: a PyBullet
  step's cost depends on the state, contacts above all, and a policy's states are not random
  actions' states);
* ES: SCN-16 with the paper's settings (population 60), serial evaluator, steady state
  (generations after the first), against the bare rate and against the bare simulator replaying
  the ES members' own episodes of the last generation (same reset seeds, same actions: the
  simulator's rate on the states ES visits, as in benchmarks/es_speed.py), and replaying them
  on 60 envs stepped in turn, as ES's batched member runner steps them (60 physics clients whose
  states take turns in the caches).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np

from es_speed import TimedEnv
from scn.envs import make_env
from scn.envs.pybullet import ATLAS_ID, ROBOSCHOOL_IDS
from scn.trainers import RunSpec, train
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig

TRAINED = ("HopperBulletEnv-v0", ATLAS_ID)
TARGETS = {ATLAS_ID: 1.8}
"""Issue 48's speed-up targets of the batched robots (CPU-second rates); 1.3x elsewhere."""


class Clock:
    """Wall-clock and CPU seconds since it was started."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def rates(self, steps: int) -> tuple[float, float]:
        """(steps per wall second, steps per CPU second) since the start."""
        return (steps / (time.perf_counter() - self.wall),
                steps / (time.process_time() - self.cpu))


class BareLoop:
    """One env stepped with uniform random actions, resets included, for as many CPU seconds
    as asked at a time; adds up its steps and seconds."""

    def __init__(self, env_id: str):
        self.env = make_env(env_id)
        self.env.reset(seed=0)
        rng = np.random.default_rng(0)
        self.actions = rng.uniform(-1, 1, (100_000, *self.env.action_space.shape)).astype(
            np.float32)
        self.steps, self.wall, self.cpu = 0, 0.0, 0.0

    def run(self, seconds: float) -> BareLoop:
        steps, clock = 0, Clock()
        while time.process_time() - clock.cpu < seconds:
            start = (self.steps + steps) % 99_000
            for a in self.actions[start:start + 500]:
                _, _, terminated, truncated, _ = self.env.step(a)
                if terminated or truncated:
                    self.env.reset()
            steps += 500
        self.steps += steps
        self.wall += time.perf_counter() - clock.wall
        self.cpu += time.process_time() - clock.cpu
        return self

    def rates(self) -> tuple[float, float]:
        """(wall, CPU) steps/s over every run so far."""
        return self.steps / self.wall, self.steps / self.cpu

    def close(self) -> None:
        self.env.close()


def bare(env_id: str, seconds: float = 3.0) -> tuple[float, float]:
    """(wall, CPU) steps/s of random actions with resets, over about ``seconds`` of CPU."""
    loop = BareLoop(env_id).run(seconds)
    loop.close()
    return loop.rates()


def physics_share(env_id: str, seconds: float) -> float:
    """Fraction of a bare env's CPU time spent in the physics (the scene's ``global_step``,
    PyBullet's ``stepSimulation``): what no change of the robot's Python side can remove. Timed
    in a run of its own, so that the timer's calls stay out of the old/new rates."""
    loop = BareLoop(env_id)
    scene, physics = loop.env.unwrapped.scene, [0.0]
    step = scene.global_step

    def timed():
        start = time.process_time()
        step()
        physics[0] += time.process_time() - start

    scene.global_step = timed
    loop.run(seconds)
    loop.close()
    return physics[0] / loop.cpu


def old_and_new(env_id: str, seconds: float, rounds: int) -> tuple[tuple[float, float], ...]:
    """(wall, CPU) bare rates of the package's per-joint robot (``ID@batched=False``, for Atlas
    our robot on the same per-joint calls) and of the batched one (``ID``, the default), each
    stepped for ``seconds`` of CPU in all, in ``rounds`` alternating turns (same actions), so
    that a change in the machine's load falls on both."""
    old, new = BareLoop(f"{env_id}@batched=False"), BareLoop(env_id)
    for _ in range(rounds):
        old.run(seconds / rounds)
        new.run(seconds / rounds)
    old.close()
    new.close()
    return old.rates(), new.rates()


def creation_ms(env_id: str, repeats: int = 5) -> tuple[float, float]:
    """Median milliseconds of ``make_env`` alone and of ``make_env`` + the first ``reset``."""
    made, ready = [], []
    for i in range(repeats):
        start = time.perf_counter()
        env = make_env(env_id)
        made.append(time.perf_counter() - start)
        env.reset(seed=i)
        ready.append(time.perf_counter() - start)
        env.close()
    return 1e3 * statistics.median(made), 1e3 * statistics.median(ready)


def steady_train(run: RunSpec, cfg) -> tuple[float, float]:
    """(wall, CPU) steps/s of a training run from its first progress report on (the first
    iteration or generation, which compiles, is left out)."""
    marks: list[tuple[int, Clock]] = []
    with tempfile.TemporaryDirectory() as tmp:
        train(run, cfg, os.path.join(tmp, "run"),
              progress=lambda info: marks.append((info.timesteps, Clock())))
    (first, clock), (last, _) = marks[0], marks[-1]
    # the last report's clock was started at that report: the rates up to it
    wall = marks[-1][1].wall - clock.wall
    cpu = marks[-1][1].cpu - clock.cpu
    return (last - first) / wall, (last - first) / cpu


def ppo_rate(env_id: str, iterations: int) -> tuple[tuple[float, float], list[tuple[int, list]]]:
    """Steady-state PPO (wall, CPU) steps/s and the episodes of its last iteration."""
    from scn.envs import vector

    original = vector.make_env
    TimedEnv.episodes = []
    vector.make_env = lambda env_id: TimedEnv(original(env_id))
    try:
        rates = steady_train(RunSpec(env_id, "mlp-64", 1, 2048 * iterations,
                                     checkpoint_every=1000), PPOConfig())
    finally:
        vector.make_env = original
    last, steps = [], 0
    for seed, actions in reversed(TimedEnv.episodes):  # the last 2048 steps' episodes
        if steps >= 2048:
            break
        last.insert(0, (seed, actions))
        steps += len(actions)
    return rates, last


def es_rate(env_id: str, steps: int) -> tuple[tuple[float, float], list[tuple[int, list]]]:
    """Steady-state ES (wall, CPU) steps/s and the last generation's 60 member episodes."""
    from scn.trainers import evaluators

    original = evaluators.make_env
    TimedEnv.episodes = []
    evaluators.make_env = lambda env_id: TimedEnv(original(env_id))
    try:
        rates = steady_train(RunSpec(env_id, "scn-16", 1, steps, checkpoint_every=1000),
                             ESConfig())
        return rates, TimedEnv.episodes[-60:]
    finally:
        evaluators.make_env = original


def replayed(env_id: str, episodes: list[tuple[int, list]]) -> tuple[float, float]:
    """(wall, CPU) steps/s of the bare env replaying recorded episodes (resets included)."""
    env = make_env(env_id)
    env.reset(seed=0)  # the connection and the robot's loading are not part of an episode
    steps, clock = 0, Clock()
    for seed, actions in episodes:
        env.reset(seed=seed)
        for a in actions:
            env.step(a)
        steps += len(actions)
    rates = clock.rates(steps)
    env.close()
    return rates


def replayed_interleaved(env_id: str, episodes: list[tuple[int, list]]) -> tuple[float, float]:
    """(wall, CPU) steps/s replaying the same episodes with one env each, stepped in turn (env 1,
    env 2, ..., env 1, ...), as ES's batched member runner steps its envs."""
    envs = [make_env(env_id) for _ in episodes]
    for env in envs:
        env.reset(seed=0)
    steps, clock = 0, Clock()
    for env, (seed, _) in zip(envs, episodes, strict=True):
        env.reset(seed=seed)
    for t in range(max(len(a) for _, a in episodes)):
        for env, (_, actions) in zip(envs, episodes, strict=True):
            if t < len(actions):
                env.step(actions[t])
                steps += 1
    rates = clock.rates(steps)
    for env in envs:
        env.close()
    return rates


def ratio(a: tuple[float, float], b: tuple[float, float]) -> str:
    return f"{a[0] / b[0]:.0%} wall, {a[1] / b[1]:.0%} CPU"


def fmt(r: tuple[float, float]) -> str:
    return f"{r[0]:6.0f} / {r[1]:6.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ppo-iterations", type=int, default=6)
    parser.add_argument("--es-steps", type=int, default=30_000)
    parser.add_argument("--bare-seconds", type=float, default=8.0,
                        help="CPU seconds of each bare env in the old/new table")
    parser.add_argument("--rounds", type=int, default=8, help="alternating turns of old and new")
    parser.add_argument("--bare-only", action="store_true", help="the old/new table alone")
    args = parser.parse_args()
    with open("/proc/cpuinfo") as f:
        cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    print(f"machine: {cpu}, {len(os.sched_getaffinity(0))} core(s) available, load average "
          f"{os.getloadavg()[0]:.1f} at the start; rates are steps/s per wall / per CPU second")
    print("bare env: old = the per-joint robot (ID@batched=False), new = the batched one (ID); "
          "physics = the old step's CPU share in stepSimulation, ceiling = 1 / that share")
    print(f"{'env':34s} {'old wall / CPU':>15s} {'new wall / CPU':>15s} {'new/old CPU':>11s} "
          f"{'target':>6s} {'physics':>7s} {'ceiling':>7s} {'make_env ms':>12s} "
          f"{'+ 1st reset ms':>15s}")
    for env_id in ROBOSCHOOL_IDS:
        old, new = old_and_new(env_id, args.bare_seconds, args.rounds)
        share = physics_share(f"{env_id}@batched=False", args.bare_seconds / 4)
        made, ready = creation_ms(env_id)
        print(f"{env_id:34s} {fmt(old):>15s} {fmt(new):>15s} {new[1] / old[1]:10.2f}x "
              f"{TARGETS.get(env_id, 1.3):5.1f}x {share:7.0%} {1 / share:6.2f}x {made:12.1f} "
              f"{ready:15.1f}")
    if args.bare_only:
        return
    for env_id in TRAINED:
        sim = bare(env_id)  # again, next to the trainer's run
        ppo, episodes = ppo_rate(env_id, args.ppo_iterations)
        rep = replayed(env_id, episodes)
        print(f"{env_id}: PPO mlp-64 steady state {fmt(ppo)} = {ratio(ppo, sim)} of the bare "
              f"rate ({fmt(sim)}, measured just before); {ratio(ppo, rep)} of the bare env "
              f"replaying its last iteration's {len(episodes)} episodes ({fmt(rep)})")
        sim = bare(env_id)
        es, episodes = es_rate(env_id, args.es_steps)
        rep = replayed(env_id, episodes)
        mean_len = np.mean([len(a) for _, a in episodes])
        print(f"{env_id}: ES scn-16 serial steady state {fmt(es)} = {ratio(es, sim)} of the bare "
              f"rate ({fmt(sim)}); {ratio(es, rep)} of the bare env replaying the last "
              f"generation's {len(episodes)} episodes one after the other ({fmt(rep)}, mean "
              f"length {mean_len:.0f})")
        inter = replayed_interleaved(env_id, episodes)
        print(f"{env_id}:   the same episodes on {len(episodes)} envs stepped in turn, as ES does: "
              f"{fmt(inter)}; ES = {ratio(es, inter)} of it")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
