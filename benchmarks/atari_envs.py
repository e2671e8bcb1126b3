"""Bare Atari vector-env rates with DeepMind's preprocessing, side by side: ours, ale-py, envpool.

Run: python benchmarks/atari_envs.py [--game Breakout] [--num-envs 8] [--steps 2000]

Steps ``num_envs`` envs of ``<game>NoFrameskip-v4`` with uniformly random actions (no policy)
and prints agent steps per second (1 step = 4 emulator frames) for:

* ``scn``: ``scn.envs.atari.AtariEnvs``, Baselines' wrappers in Python, one env after another
  (exact Baselines semantics, exact resume by replay; what ``--backend gymnasium`` trains on);
* ``ale-vector``: ale-py's ``AtariVectorEnv`` (C++ threads, preprocessing built in: noop 30,
  frameskip 4 with max-pool, 84x84 gray, 4 frames, episodic life, fire reset, reward clipping);
* ``envpool``: envpool's ``Breakout-v5`` task with the same settings (C++ threads).

Gymnasium's ``AtariPreprocessing`` + ``FrameStackObservation`` needs OpenCV (``cv2``), which
is not installed here; it is timed when importable. The C++ envs differ from Baselines in
details (docs/benchmarks.md); the ratio says what exact semantics cost.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def rate(step, reset, num_envs: int, steps: int, n_actions: int) -> float:
    rng = np.random.default_rng(0)
    reset()
    actions = rng.integers(0, n_actions, (steps, num_envs))
    for a in actions[:20]:
        step(a)
    t = time.perf_counter()
    for a in actions[20:]:
        step(a)
    return (steps - 20) * num_envs / (time.perf_counter() - t)


def ours(game: str, n: int, steps: int) -> float:
    from scn.envs.atari import AtariEnvs

    envs = AtariEnvs(f"{game}NoFrameskip-v4", n, 0)
    try:
        return rate(envs.step, envs.reset, n, steps, envs.action_space.n)
    finally:
        envs.close()


def ale_vector(game: str, n: int, steps: int) -> float:
    from ale_py.vector_env import AtariVectorEnv

    name = "".join("_" + c.lower() if c.isupper() else c for c in game).lstrip("_")
    env = AtariVectorEnv(name, n, episodic_life=True, reward_clipping=True, use_fire_reset=True,
                         noop_max=30, stack_num=4, frameskip=4, maxpool=True)
    try:
        return rate(env.step, env.reset, n, steps, env.single_action_space.n)
    finally:
        env.close()


def envpool_atari(game: str, n: int, steps: int) -> float:
    import envpool

    env = envpool.make_gymnasium(f"{game}-v5", num_envs=n, episodic_life=True, reward_clip=True,
                                 noop_max=30, stack_num=4, frame_skip=4,
                                 repeat_action_probability=0.0, use_fire_reset=True)
    return rate(env.step, env.reset, n, steps, env.action_space.n)


def gymnasium_preprocessing(game: str, n: int, steps: int) -> float:
    import ale_py
    import gymnasium as gym

    gym.register_envs(ale_py)

    def make():
        env = gym.make(f"{game}NoFrameskip-v4")
        env = gym.wrappers.AtariPreprocessing(env, noop_max=30, frame_skip=4,
                                              terminal_on_life_loss=True)
        return gym.wrappers.FrameStackObservation(env, 4)

    envs = gym.vector.SyncVectorEnv([make for _ in range(n)])
    try:
        return rate(envs.step, envs.reset, n, steps, envs.single_action_space.n)
    finally:
        envs.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--game", default="Breakout")
    ap.add_argument("--num-envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=2000, help="vector steps per backend")
    args = ap.parse_args()
    print(f"{args.game}, {args.num_envs} envs, random actions, {os.cpu_count()} CPUs; agent "
          "steps/s (4 frames each)")
    results = {}
    for name, fn in (("scn", ours), ("ale-vector", ale_vector), ("envpool", envpool_atari),
                     ("gymnasium-preprocessing", gymnasium_preprocessing)):
        try:
            results[name] = fn(args.game, args.num_envs, args.steps)
        except Exception as e:  # a missing package (Gymnasium's wrapper needs OpenCV)
            if not isinstance(e, ImportError) and type(e).__name__ != "DependencyNotInstalled":
                raise
            print(f"{name:>24}: skipped ({e})")
            continue
        print(f"{name:>24}: {results[name]:8.0f} steps/s  ({results[name] / results['scn']:.2f}x "
              "scn)")


if __name__ == "__main__":
    main()
