"""Probe ES runs' unperturbed policies: how large their actions are, and what they return when
their actions are perturbed at test time.

An unperturbed ES policy that stands still (return ~0) may be a gait too weak to leave the rest
state, or no gait at all; Gaussian action noise tells the two apart. Prints, per run, the mean
absolute action of a noise-free episode and the mean return over EPISODES episodes at each
action-noise std (0 first).

    python scripts/es_theta_probe.py RUN_DIR... [--noise 0,0.01,0.1,0.3] [--episodes 5]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from scn.evaluate import evaluate, load_run


def mean_abs_action(policy, env_id: str, seed: int) -> float:
    """Mean |action| over one noise-free episode."""
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        action = policy.act(obs)
        total += float(np.abs(action).mean())
        steps += 1
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    env.close()
    return total / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--noise", default="0,0.01,0.1,0.3")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=100, help="first episode's reset seed")
    args = parser.parse_args()
    stds = [float(x) for x in args.noise.split(",")]
    print("| run | mean abs. action | " + " | ".join(f"noise {s:g}" for s in stds) + " |")
    print("| --- | ---: | " + " | ".join("---:" for _ in stds) + " |")
    for run in args.runs:
        policy, config = load_run(run)
        env_id = config["env_id"]
        returns = [evaluate(policy, env_id, args.episodes, action_noise=s, seed=args.seed).returns
                   for s in stds]
        cells = [f"{np.mean(r):.0f}" for r in returns]
        print(f"| {run} | {mean_abs_action(policy, env_id, args.seed):.3f} | "
              + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
