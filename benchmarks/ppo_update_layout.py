"""PPO update: Adam on the parameter tree against Adam on one flat vector (what ppo.py does).

Run: taskset -c 0 .venv/bin/python benchmarks/ppo_update_layout.py
One jitted iteration of the ppo2 MuJoCo defaults (2048 samples, 32 minibatches x 10 epochs) on
HalfCheetah-v5 sizes, mlp-64 with the 2x64 critic, random data; best of 5 calls after a warm-up.
The flat variant (``optax.flatten``, in ``ppo.make_optimizer``) ravels gradients and params for
the clip and Adam and unravels the updates: fewer, larger XLA ops per minibatch step.
docs/benchmarks.md records the result.
"""

from __future__ import annotations

import time

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import optax

from scn.policies import make_critic, make_policy
from scn.trainers.common import linear_schedule
from scn.trainers.ppo import (
    PPOConfig,
    PPOState,
    epoch_permutations,
    make_optimizer,
    make_update,
)
from scn.trainers.rollout import Batch


def best_ms(update, state, batch, permutations) -> float:
    state, m = update(state, batch, permutations)
    jax.block_until_ready(m)
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        state, m = update(state, batch, permutations)
        jax.block_until_ready(m)
        best = min(best, time.perf_counter() - start)
    return best * 1e3


def main() -> None:
    env = gym.make("HalfCheetah-v5")
    cfg = PPOConfig()
    policy = make_policy("mlp-64", "ppo", env.observation_space, env.action_space)
    critic = make_critic(policy.obs_shape)
    params = {"policy": policy.init(jax.random.key(0)),
              "critic": critic.init(jax.random.key(1), jnp.zeros((1, *policy.obs_shape)))}
    rng, t = np.random.default_rng(0), cfg.num_steps
    f32 = lambda *shape: rng.standard_normal(shape).astype(np.float32)  # noqa: E731
    batch = Batch(f32(t, 1, 17), np.zeros((t, 1), np.float32), f32(t, 1, 6), f32(t, 1),
                  np.zeros((t, 1), np.float32), f32(1, 17))
    tree = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm),
                       optax.adam(linear_schedule(cfg.learning_rate, 320, 100), eps=cfg.adam_eps))
    flat = make_optimizer(cfg, 100)  # the same chain under optax.flatten
    perms = epoch_permutations(cfg, 0, 0)
    tree_ms = best_ms(make_update(policy, critic, cfg, tree), PPOState(params, tree.init(params)),
                      batch, perms)
    flat_ms = best_ms(make_update(policy, critic, cfg, flat), PPOState(params, flat.init(params)),
                      batch, perms)
    print("PPO update, one iteration (2048 samples, 320 minibatch steps), mlp-64:")
    print(f"  Adam on the parameter tree:          {tree_ms:6.1f} ms")
    change = flat_ms / tree_ms - 1
    print(f"  Adam on one flat vector (ppo.py):    {flat_ms:6.1f} ms  ({change:+.0%})")


if __name__ == "__main__":
    main()
