"""Where one PPO env step goes: simulator, host loop pieces, and the update's share.

Run: taskset -c 0 .venv/bin/python benchmarks/ppo_step_breakdown.py [--policy mlp-64]
Prints microseconds per env step for HalfCheetah-v5 with 1 env and the ppo2 defaults. The pieces
are timed inside a rollout (a copy of ``ppo.collect`` with timers): the MuJoCo step between two
host calls leaves the caches cold, so each piece costs several times its warm microbenchmark.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

from ppo_vs_sb3 import ENV, bare_simulator
from scn.envs.vector import make_host_envs
from scn.policies import make_critic, make_policy
from scn.trainers.host_kernels import Rollout
from scn.trainers.ppo import (
    HostAgent,
    PPOConfig,
    PPOState,
    collect,
    epoch_permutations,
    make_optimizer,
    make_update,
)

STEPS = 8192


def timed_rollout(envs, agent, obs_n, steps: int) -> dict[str, float]:
    """``ppo.collect``'s loop with timers; microseconds per step of each piece."""
    clock = time.perf_counter
    spent = {"sim": 0.0, "envs": 0.0, "agent": 0.0}
    env = envs.envs[0]
    raw_step = env.step

    def sim_step(action):
        start = clock()
        out = raw_step(action)
        spent["sim"] += clock() - start
        return out

    env.step = sim_step
    r = Rollout.allocate(agent.policy, agent.draw_noise(steps, 1))
    r.obs[0] = obs_n
    agent.act(0, r)
    for t in range(steps):
        t0 = clock()
        obs, reward, done, _ = envs.step(r.env_actions[t])
        t1 = clock()
        agent.step(t, r, obs, reward, done)
        spent["envs"] += t1 - t0
        spent["agent"] += clock() - t1
    del env.step
    spent["envs"] -= spent["sim"]
    return {k: v / steps * 1e6 for k, v in spent.items()}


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
    obs_n = agent.observe(envs.reset())
    collect(envs, agent, obs_n, 64)  # compile (or load) the host kernels
    sim = 1e6 / bare_simulator(STEPS)  # microseconds per step
    pieces = timed_rollout(envs, agent, obs_n, STEPS)
    start = time.perf_counter()
    batch, _, _ = collect(envs, agent, obs_n, STEPS)
    loop = (time.perf_counter() - start) / STEPS * 1e6

    optimizer = make_optimizer(cfg, 100)
    update = make_update(policy, critic, cfg, optimizer)
    state = PPOState(params, optimizer.init(params))
    half = jax.tree.map(lambda x: x[:cfg.num_steps], batch._replace(last_obs=batch.last_obs))
    perms = epoch_permutations(cfg, 0, 0)
    state, m = update(state, half, perms)
    jax.block_until_ready(m)
    start = time.perf_counter()
    for _ in range(3):
        state, m = update(state, half, perms)
        jax.block_until_ready(m)
    upd = (time.perf_counter() - start) / 3 / cfg.num_steps * 1e6

    rows = {
        "bare simulator (random actions)": sim,
        "in the rollout: gym env.step": pieces["sim"],
        "in the rollout: GymnasiumEnvs bookkeeping": pieces["envs"],
        "in the rollout: agent.step (one call)": pieces["agent"],
        "whole host rollout loop (no timers)": loop,
        "jitted update, per env step": upd,
    }
    print(f"PPO on {ENV}, 1 env, policy {args.policy}: microseconds per env step")
    for name, us in rows.items():
        print(f"  {name:<44} {us:7.1f}")
    total = loop + upd
    print(f"  {'=> PPO per env step':<44} {total:7.1f}  ({1e6 / total:.0f} steps/s, "
          f"{sim / total:.0%} of the bare simulator's rate)")


if __name__ == "__main__":
    main()
