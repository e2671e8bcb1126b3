"""The README's main job for now: OpenAI-ES trains an SCN-16 on CartPole-v1 in about a minute.

Each generation samples ``pairs`` mirrored perturbations of the flat parameter vector, plays one
episode per member with the numpy inference path, ranks the returns and takes an Adam step
(sigma 0.1, lr 0.01 and L2 0.005 as in the paper / Salimans et al.). It prints the learning curve.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import jax
import numpy as np
import optax

from scn.envs import make_env
from scn.policies import InferencePolicy, count_params, make_policy, ravel
from scn.trainers.es import mirrored_gradient


@dataclass(frozen=True)
class DemoConfig:
    """Train a tiny SCN with ES on a fast Gymnasium task and print its learning curve."""

    env: str = "CartPole-v1"
    """Gymnasium env id."""
    policy: str = "scn-16"
    """Policy spec (ES family: scn-16 = one hidden layer of 16)."""
    generations: int = 80
    """Number of ES generations."""
    pairs: int = 16
    """Mirrored perturbation pairs per generation (population = 2 x pairs)."""
    sigma: float = 0.1
    """Perturbation std."""
    learning_rate: float = 0.01
    """Adam step size."""
    l2_coef: float = 0.005
    """L2 coefficient on the parameters."""
    seed: int = 0
    """Seed of every random stream."""


def episode_return(env, policy: InferencePolicy, seed: int) -> tuple[float, int]:
    obs, _ = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy.act(obs).item())
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    return total, steps


def run_demo(cfg: DemoConfig) -> list[dict]:
    env = make_env(cfg.env)
    policy = make_policy(cfg.policy, "es", env.observation_space, env.action_space)
    flat, unravel = ravel(policy.init(jax.random.key(cfg.seed)))
    theta = np.asarray(flat, np.float64)
    optimizer = optax.adam(cfg.learning_rate)
    opt_state = optimizer.init(theta)
    rng = np.random.default_rng(cfg.seed)

    def score(vec: np.ndarray, seed: int) -> tuple[float, int]:
        return episode_return(env, InferencePolicy(policy, unravel(vec.astype(np.float32))), seed)

    print(f"ES {policy.spec.name} on {cfg.env}: {count_params(policy).total} params, "
          f"population {2 * cfg.pairs}, sigma {cfg.sigma}")
    print(f"{'gen':>4} {'timesteps':>10} {'pop mean':>9} {'pop max':>8} {'theta':>7} {'s':>6}")
    curve, steps, start = [], 0, time.perf_counter()
    for gen in range(cfg.generations):
        noise = rng.standard_normal((cfg.pairs, theta.size))
        seeds = rng.integers(2**31, size=cfg.pairs)  # a pair shares its episode seed
        pos = [score(theta + cfg.sigma * e, int(s)) for e, s in zip(noise, seeds, strict=True)]
        neg = [score(theta - cfg.sigma * e, int(s)) for e, s in zip(noise, seeds, strict=True)]
        ret_pos, ret_neg = (np.array([r for r, _ in half]) for half in (pos, neg))
        steps += sum(n for _, n in pos + neg)
        grad = mirrored_gradient(noise, ret_pos, ret_neg)
        updates, opt_state = optimizer.update(-grad + cfg.l2_coef * theta, opt_state)
        theta = np.asarray(optax.apply_updates(theta, updates))
        current, _ = score(theta, int(rng.integers(2**31)))  # logged, never used in the update
        all_ret = np.concatenate([ret_pos, ret_neg])
        row = {"generation": gen + 1, "timesteps": steps, "pop_mean": float(all_ret.mean()),
               "pop_max": float(all_ret.max()), "theta_return": current,
               "wall_s": time.perf_counter() - start}
        curve.append(row)
        print(f"{gen + 1:>4} {steps:>10} {row['pop_mean']:>9.1f} {row['pop_max']:>8.1f} "
              f"{current:>7.1f} {row['wall_s']:>6.1f}")
    env.close()
    last = curve[-1]
    print(f"done: {last['timesteps']} env steps in {last['wall_s']:.0f} s; unperturbed policy "
          f"return {last['theta_return']:.0f}, population mean {last['pop_mean']:.0f}")
    return curve
