"""Steps per second of the JAX driving envs: a jitted ``lax.scan`` of 100 batched steps.

Run: .venv/bin/python benchmarks/driving_speed.py [--scenario left_turn merge] [--batch 1 64 4096]
Each step draws uniform random actions in [-1, 1] and auto-resets finished envs with
``autoreset_step_batch`` (the state becomes ``where(done, fresh episode from the step's keys,
state)``; it spawns only the finished envs when they are at most B/8), keys split per step as a
trainer would; every observation entry is consumed. One warm-up call (compile + first run), then
the best of ``--repeats`` timed calls. ``--literal`` also times the loop written literally as
``step_batch`` + ``reset_batch`` + ``where``, which spawns and observes every env twice a step.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

from scn.envs.driving import SCENARIOS, make_driving_env
from scn.envs.driving.scenarios import _select


def make_rollout(env, batch: int, steps: int, literal: bool):
    def body(carry, _):
        state, key = carry
        key, k_act, k_env = jax.random.split(key, 3)
        actions = jax.random.uniform(k_act, (batch, 1), minval=-1.0, maxval=1.0)
        keys = jax.random.split(k_env, batch)
        if literal:
            state, obs, reward, done, _ = env.step_batch(state, actions)
            fresh, obs0 = env.reset_batch(keys)
            state = _select(done, fresh, state)
            obs = jnp.where(done[:, None], obs0, obs)
        else:
            state, obs, reward, done, _ = env.autoreset_step_batch(state, actions, keys)
        # consume every observation entry (a policy would), or XLA computes only what is used
        return (state, key), (reward.sum(), done.sum(), obs.sum())

    @jax.jit
    def rollout(state, key):
        return jax.lax.scan(body, (state, key), None, length=steps)

    return rollout


def measure(scenario: str, batch: int, steps: int, repeats: int, literal: bool) -> float:
    env = make_driving_env(scenario)
    state, _ = env.reset_batch(jax.random.split(jax.random.key(0), batch))
    rollout = make_rollout(env, batch, steps, literal)
    carry, out = rollout(state, jax.random.key(1))  # warm-up: compile + one run
    jax.block_until_ready(out)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        carry, out = rollout(*carry)
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - start)
    return batch * steps / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--batch", nargs="+", type=int, default=[1, 64, 4096])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--literal", action="store_true",
                        help="also time step_batch + reset_batch + where")
    args = parser.parse_args()
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; scan of {args.steps} steps, "
          f"random actions, auto-reset every step")
    for scenario in args.scenario:
        for batch in args.batch:
            sps = measure(scenario, batch, args.steps, args.repeats, literal=False)
            line = f"{scenario:10s} B={batch:5d}  autoreset_step_batch: {sps:12,.0f} steps/s"
            if args.literal:
                lit = measure(scenario, batch, args.steps, args.repeats, literal=True)
                line += f"   step_batch+reset_batch+where: {lit:12,.0f} steps/s"
            print(line, flush=True)


if __name__ == "__main__":
    main()
