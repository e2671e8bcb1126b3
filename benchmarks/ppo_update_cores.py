"""The driving PPO update on one core and on two: does XLA:CPU use the second core?

Run it twice: `taskset -c 0 .venv/bin/python benchmarks/ppo_update_cores.py` (one core) and
`.venv/bin/python benchmarks/ppo_update_cores.py` (both). One jitted update of 2 epochs over
64 envs x 128 steps of the driving envs' 52-entry observation with the 2x64 critic, random data,
best of 5 calls after a warm-up; 16 minibatches (the driving set's 512 samples each) and 4 (2048).
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from ppo_update_layout import best_ms
from scn.policies import ActionSpace, make_critic, make_policy
from scn.trainers.ppo import (
    PPOConfig,
    PPOState,
    epoch_permutations,
    make_optimizer,
    make_update,
)
from scn.trainers.rollout import Batch

OBS, ENVS, STEPS, EPOCHS = 52, 64, 128, 2


def main() -> None:
    print(f"{len(os.sched_getaffinity(0))} core(s); microseconds per sample per epoch:")
    rng = np.random.default_rng(0)
    f32 = lambda *shape: rng.standard_normal(shape).astype(np.float32)  # noqa: E731
    zeros = np.zeros((STEPS, ENVS), np.float32)
    batch = Batch(f32(STEPS, ENVS, OBS), zeros, f32(STEPS, ENVS, 1), f32(STEPS, ENVS), zeros,
                  f32(ENVS, OBS))
    for spec in ("scn-16", "mlp-64"):
        for minibatches in (16, 4):
            cfg = PPOConfig(num_envs=ENVS, num_steps=STEPS, num_minibatches=minibatches,
                            update_epochs=EPOCHS)
            policy = make_policy(spec, "ppo", (OBS,), ActionSpace.box(1))
            critic = make_critic((OBS,))
            params = {"policy": policy.init(jax.random.key(0)),
                      "critic": critic.init(jax.random.key(1), jnp.zeros((1, OBS)))}
            optimizer = make_optimizer(cfg, 100)
            update = make_update(policy, critic, cfg, optimizer)
            state = PPOState(params, optimizer.init(params))
            per_sample = (best_ms(update, state, batch, epoch_permutations(cfg, 0, 0)) * 1e3
                          / (cfg.batch_size * EPOCHS))
            print(f"  {spec:7} {minibatches:2} minibatches of {cfg.batch_size // minibatches:4}: "
                  f"{per_sample:.2f}")


if __name__ == "__main__":
    main()
