"""PPO training speed: scn against Stable-Baselines3, and against the bare simulator, in one run.

Same env (HalfCheetah-v5, 1 env), same policy (mlp-64, tanh, separate 2x64 critic), same
hyperparameters (Baselines ppo2 MuJoCo defaults: 2048 steps x 10 epochs x 32 minibatches, Adam
3e-4 annealed, obs + reward normalisation). Prints steps/s of each and the ratios.

Run (SB3 needs PyTorch; the CPU build is `pip install torch==2.13.0 stable-baselines3`):
    taskset -c 0 .venv/bin/python benchmarks/ppo_vs_sb3.py [--steps 40960]
`taskset -c 0` pins everything to one core so both trainers get the same machine.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import tempfile
import time

import gymnasium as gym
import numpy as np

ENV = "HalfCheetah-v5"


def bare_simulator(steps: int) -> float:
    """Steps/s of ``gym.make(ENV).step`` with random actions and resets: the ceiling."""
    env = gym.make(ENV)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *env.action_space.shape))
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def bare_envpool(steps: int) -> float:
    """Steps/s of one envpool env stepped synchronously from Python with random actions."""
    import envpool

    env = envpool.make_gymnasium(ENV, num_envs=1, seed=0)
    env.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 1, *env.action_space.shape))
    start = time.perf_counter()
    for a in actions:
        env.step(a)  # envpool resets finished episodes by itself
    return steps / (time.perf_counter() - start)


def ours(steps: int, backend: str = "gymnasium") -> tuple[float, float]:
    """(steady-state steps/s excluding the first iteration, which compiles; overall steps/s)."""
    from scn.trainers import RunSpec, train
    from scn.trainers.ppo import PPOConfig

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run")
        start = time.perf_counter()
        train(RunSpec(ENV, "mlp-64", 1, steps, backend, checkpoint_every=1000), PPOConfig(),
                  out)
        total = time.perf_counter() - start
        with open(os.path.join(out, "progress.csv"), newline="") as f:
            rows = list(csv.DictReader(f))
    walls = [float(r["wall_s"]) for r in rows]
    steady = (int(rows[-1]["timesteps"]) - int(rows[0]["timesteps"])) / (walls[-1] - walls[0])
    return steady, steps / total


def sb3(steps: int) -> float:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.manual_seed(0)
    env = VecNormalize(make_vec_env(ENV, n_envs=1, seed=0), norm_obs=True, norm_reward=True,
                       clip_obs=10.0, clip_reward=10.0, gamma=0.99)
    model = PPO("MlpPolicy", env, n_steps=2048, batch_size=64, n_epochs=10,
                learning_rate=lambda frac: 3e-4 * frac, gamma=0.99, gae_lambda=0.95,
                clip_range=0.2, clip_range_vf=0.2, ent_coef=0.0, vf_coef=0.5,
                max_grad_norm=0.5, seed=0, device="cpu", verbose=0,
                policy_kwargs={"net_arch": {"pi": [64, 64], "vf": [64, 64]},
                               "activation_fn": torch.nn.Tanh})
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=40960, help="training steps per trainer")
    args = parser.parse_args()
    import torch

    with open("/proc/cpuinfo") as f:
        cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    print(f"machine: {cpu}, {len(os.sched_getaffinity(0))} core(s) available to this process, "
          f"python {platform.python_version()}, torch {torch.__version__} "
          f"({torch.get_num_threads()} threads)")
    sim = bare_simulator(20000)
    steady, overall = ours(args.steps)
    theirs = sb3(args.steps)
    try:
        pool_sim = bare_envpool(20000)
        pool_steady, _ = ours(args.steps, "envpool")
    except ImportError:
        pool_sim = pool_steady = None
    print(f"bare simulator ({ENV}, random actions): {sim:8.0f} steps/s")
    print(f"scn PPO, steady state (after compile):      {steady:8.0f} steps/s "
          f"= {steady / sim:.0%} of the simulator, {steady / theirs:.1f}x SB3")
    print(f"scn PPO, overall incl. JIT compile:         {overall:8.0f} steps/s "
          f"= {overall / sim:.0%} of the simulator, {overall / theirs:.1f}x SB3")
    print(f"Stable-Baselines3 PPO:                      {theirs:8.0f} steps/s "
          f"= {theirs / sim:.0%} of the simulator")
    if pool_sim is not None:
        print(f"bare envpool ({ENV}, 1 env, random actions): {pool_sim:8.0f} steps/s")
        print(f"scn PPO --backend envpool, steady state:    {pool_steady:8.0f} steps/s "
              f"= {pool_steady / sim:.0%} of the Gymnasium simulator, "
              f"{pool_steady / pool_sim:.0%} of bare envpool, {pool_steady / theirs:.1f}x SB3")


if __name__ == "__main__":
    main()
