"""Mean return of the uniform random policy (the baseline docs/results.md compares with).

Usage: python scripts/random_policy_returns.py ENV_ID [EPISODES]  (reset seeds 0, 1, ...)
"""

import sys

import numpy as np

from scn.envs import make_env


def main(env_id: str, episodes: int = 100) -> None:
    env = make_env(env_id)
    rng = np.random.default_rng(0)
    returns, lengths = [], []
    for seed in range(episodes):
        env.reset(seed=seed)
        total, steps, done = 0.0, 0, False
        while not done:
            _, r, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
            total, steps, done = total + r, steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
    print(f"{env_id}: random policy, {episodes} episodes: return {np.mean(returns):.1f} +- "
          f"{np.std(returns):.1f} (min {np.min(returns):.1f}, max {np.max(returns):.1f}), "
          f"length {np.mean(lengths):.0f}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 100)
