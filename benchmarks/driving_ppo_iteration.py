"""One driving PPO iteration split in two: the in-XLA rollout and the update, in milliseconds.

Run: .venv/bin/python benchmarks/driving_ppo_iteration.py [--env ID] [--policy SPEC]
     [--num-envs 256 --num-steps 32 --num-minibatches 4 --update-epochs 4]
(defaults: the driving experiment's PPO settings). Median of 10 calls of each after a warm-up;
no logging or checkpoints, so the sum is what the training loop's per-iteration rate tends to.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from scn.envs import make_jax_env
from scn.envs.jax_envs import spaces
from scn.experiments.sets import DRIVING_PPO
from scn.policies import make_critic, make_policy
from scn.trainers.jax_collector import JaxCollector
from scn.trainers.ppo import PPOState, epoch_permutations, make_optimizer, make_update


def median_ms(fn, calls: int = 10) -> float:
    fn()
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--env", default="scn/UnprotectedLeftTurn-v1")
    parser.add_argument("--policy", default="scn-16")
    for name in ("num_envs", "num_steps", "num_minibatches", "update_epochs"):
        parser.add_argument(f"--{name.replace('_', '-')}", type=int,
                            default=getattr(DRIVING_PPO, name))
    args = parser.parse_args()
    cfg = dataclasses.replace(DRIVING_PPO, num_envs=args.num_envs, num_steps=args.num_steps,
                              num_minibatches=args.num_minibatches,
                              update_epochs=args.update_epochs)
    env = make_jax_env(args.env)
    policy = make_policy(args.policy, "ppo", *spaces(env))
    critic = make_critic(policy.obs_shape)
    collector = JaxCollector(env, policy, cfg, 1)
    params = {"policy": policy.init(jax.random.key(0)),
              "critic": critic.init(jax.random.key(1), jnp.zeros((1, *policy.obs_shape)))}
    optimizer = make_optimizer(cfg, 100)
    update = make_update(policy, critic, cfg, optimizer)
    state = PPOState(params, optimizer.init(params))
    perms = epoch_permutations(cfg, 0, 0)
    batch = {}

    def collect():
        batch["b"], _ = collector.collect(state.params["policy"])
        jax.block_until_ready(batch["b"])

    def step():
        jax.block_until_ready(update(state, batch["b"], perms))

    c, u = median_ms(collect), median_ms(step)
    n = cfg.batch_size
    print(f"{args.env} {args.policy}: {cfg.num_envs} envs x {cfg.num_steps} steps, "
          f"{cfg.num_minibatches} minibatches x {cfg.update_epochs} epochs")
    print(f"  rollout {c:6.1f} ms ({c / n * 1e3:.2f} us/sample)")
    print(f"  update  {u:6.1f} ms ({u / n * 1e3:.2f} us/sample)")
    print(f"  => {n / (c + u) * 1e3:,.0f} steps/s")


if __name__ == "__main__":
    main()
