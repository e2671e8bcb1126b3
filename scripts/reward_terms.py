"""A trained policy's return split into the env's reward terms, and the observation entries that
never move.

Usage: python scripts/reward_terms.py POLICY_FILE ENV_ID [--episodes 10] [--seed 100]

Plays ``--episodes`` deterministic episodes (reset seeds ``--seed``, ``--seed+1``, ...; the action
clipped to the action space, as in training) of the policy file (``scn train``'s ``policy.scn``) and
prints the mean episode length and return, the mean per-episode sum of every ``info["reward_*"]``
term the env reports (MuJoCo v5: survive, forward, ctrl, contact), and how many observation entries
were exactly 0 at every step. Policies that read the time (the Locomotor Net) are not supported.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from scn.envs import make_env
from scn.errors import ScnError
from scn.policies import load_policy


def measure(policy_file: str, env_id: str, episodes: int = 10, seed: int = 100) -> dict:
    """Mean length, return and reward terms per episode, and the count of always-zero entries."""
    policy = load_policy(policy_file)
    env = make_env(env_id)
    sums: dict[str, list[float]] = defaultdict(list)
    moved = None
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total: dict[str, float] = defaultdict(float)
        done = False
        while not done:
            moved = (obs != 0) if moved is None else moved | (obs != 0)
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            done = terminated or truncated
            total["length"] += 1
            total["return"] += float(reward)
            for key, value in info.items():
                if key.startswith("reward_"):
                    total[key] += float(value)
        for key, value in total.items():
            sums[key].append(value)
    env.close()
    out = {key: float(np.mean(values)) for key, values in sums.items()}
    out["always_zero"] = int(np.sum(~moved))
    out["obs_size"] = int(moved.size)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy_file")
    p.add_argument("env_id")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=100)
    args = p.parse_args(argv)
    try:
        m = measure(args.policy_file, args.env_id, args.episodes, args.seed)
    except (ScnError, OSError) as e:
        p.error(str(e))
    zero = f"{m.pop('always_zero')} of {m.pop('obs_size')}"
    print(" | ".join(f"{key} {value:.1f}" for key, value in m.items())
          + f" | observation entries always 0: {zero}")


if __name__ == "__main__":
    main()
