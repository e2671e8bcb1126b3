"""Where one PPO env step goes: simulator, host loop pieces, and the update's share.

Run: taskset -c 0 .venv/bin/python benchmarks/ppo_step_breakdown.py [--policy mlp-64]
Prints microseconds per env step for HalfCheetah-v5 with 1 env and the ppo2 defaults.
"""

from __future__ import annotations

import argparse
import time
import timeit

import jax
import jax.numpy as jnp
import numpy as np
import optax

from scn.policies import make_critic, make_policy
from scn.trainers.collectors import make_host_envs
from scn.trainers.common import linear_schedule
from scn.trainers.ppo import HostAgent, PPOConfig, PPOState, collect, make_update

ENV = "HalfCheetah-v5"


def per_call_us(fn, n: int = 5000) -> float:
    fn()
    return min(timeit.repeat(fn, number=n, repeat=3)) / n * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--policy", default="mlp-64")
    args = parser.parse_args()
    cfg = PPOConfig()
    envs = make_host_envs(ENV, 1, 0)
    policy = make_policy(args.policy, "ppo", envs.observation_space, envs.action_space)
    critic = make_critic(policy.obs_shape)
    params = {"policy": policy.init(jax.random.key(0)),
              "critic": critic.init(jax.random.key(1), jnp.zeros((1, *policy.obs_shape)))}
    agent = HostAgent(policy, cfg, 1, 0)
    agent.set_params(params["policy"])
    obs = envs.reset()
    obs_n = agent.observe(obs)
    low = np.asarray(policy.action.low, np.float32)
    high = np.asarray(policy.action.high, np.float32)
    action = np.zeros((1, policy.action.dim), np.float32)
    done, reward = np.zeros(1, bool), np.ones(1)
    noise = agent.draw_noise(1, 1)[0]
    rows = {
        "gym env.step (the bare simulator)": per_call_us(lambda: envs.envs[0].step(action[0])),
        "host envs.step (env + bookkeeping)": per_call_us(lambda: envs.step(action)),
        "numpy policy forward": per_call_us(lambda: agent._pi(obs_n, None)),
        "agent.act (forward + sampling)": per_call_us(lambda: agent.act(obs_n, None, noise)),
        "action clip": per_call_us(lambda: np.minimum(np.maximum(action, low), high)),
        "obs normalisation (+ running stats)": per_call_us(lambda: agent.observe(obs)),
        "reward scaling (+ running return std)": per_call_us(
            lambda: agent.scale_reward(reward, done)),
    }
    start = time.perf_counter()
    batch, _, _ = collect(envs, agent, obs_n, 4096, low, high)
    rows["whole host rollout loop"] = (time.perf_counter() - start) / 4096 * 1e6
    optimizer = optax.chain(optax.clip_by_global_norm(0.5),
                            optax.adam(linear_schedule(3e-4, 320, 100), eps=1e-5))
    update = make_update(policy, critic, cfg, optimizer)
    state = PPOState(params, optimizer.init(params), jax.random.key_data(jax.random.key(2)))
    half = jax.tree.map(lambda x: x[:2048], batch._replace(last_obs=batch.last_obs))
    state, m = update(state, half)
    jax.block_until_ready(m)
    start = time.perf_counter()
    for _ in range(3):
        state, m = update(state, half)
        jax.block_until_ready(m)
    rows["jitted update, per env step"] = (time.perf_counter() - start) / 3 / 2048 * 1e6
    print(f"PPO on {ENV}, 1 env, policy {args.policy}: microseconds per env step")
    for name, us in rows.items():
        print(f"  {name:<40} {us:7.1f}")
    total = rows["whole host rollout loop"] + rows["jitted update, per env step"]
    sim = rows["gym env.step (the bare simulator)"]
    print(f"  {'=> PPO per env step':<40} {total:7.1f}  ({1e6 / total:.0f} steps/s, "
          f"{sim / total:.0%} of the bare simulator's rate)")


if __name__ == "__main__":
    main()
