"""What simple policies score on the driving scenarios, and what the observation slots would hide.

Run: cd benchmarks && ../.venv/bin/python driving_reference_policies.py [--episodes 1024]
Prints, per scenario, crash / goal fractions and the mean return of: random actions (Gaussian,
mean 0, std 1, clipped), constant actions, braking forever, and the scripted gap policy of the unit
tests (true state). Then, for the left turn under the gap policy, the steps where the ego waits at
the stop line (within 8 m of the conflict zone, below 2 m/s): approaching cars within sensing range,
and how often one of them would be left out of the K = 6 slots if the slots took the nearest cars
by distance alone (the observation now lists approaching cars first). docs/driving.md quotes it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "unit"))
import test_driving_env as t  # the scripted gap policies live with their tests

CONSTANTS = (1.0, 0.7, 0.5, 0.3, 0.1, 0.05, 0.02, 0.0, -0.02)


def rollout(env, policy, n: int, key):
    """Per-env (return, crash, goal) of one episode each; ``policy(state, key) -> [B]``."""

    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        state, _ = env.reset_batch(jax.random.split(k0, n))

        def body(carry, k):
            state, ret, done, crash, goal = carry
            new, _, r, d, info = env.step_batch(state, policy(state, k)[:, None])
            live = ~done
            return (new, ret + jnp.where(live, r, 0.0), done | d, crash | (live & info["crash"]),
                    goal | (live & info["goal"])), None

        z = jnp.zeros(n, bool)
        (_, ret, _, crash, goal), _ = jax.lax.scan(
            body, (state, jnp.zeros(n), z, z, z), jax.random.split(k1, env.max_steps))
        return ret, crash, goal

    return (np.asarray(a) for a in run(key))


def hidden_approaching(env, policy, n: int, key) -> tuple[int, float, float]:
    """(waiting steps, approaching cars in range per waiting step, share of waiting steps where
    a distance-only ranking would leave an approaching car out of the slots)."""
    lay, hw, k_slots = env.layout, 0.5 * env.config.wheelbase, env.config.observed_agents
    rng2 = env.config.sensing_range ** 2

    @jax.jit
    def run(key):
        state, _ = env.reset_batch(jax.random.split(key, n))

        def body(st, _):
            new = env.step_batch(st, policy(st, None)[:, None])[0]
            ecx, ecy = st.ego_x + hw * st.ego_cos, st.ego_y + hw * st.ego_sin
            rx, ry = st.x + hw * st.cos - ecx[None], st.y + hw * st.sin - ecy[None]
            vx = st.v * st.cos - st.ego_v * st.ego_cos
            vy = st.v * st.sin - st.ego_v * st.ego_sin
            d2 = rx * rx + ry * ry
            approaching = (rx * vx + ry * vy < 0) & (d2 <= rng2)
            nearer = jnp.sum(d2[None, :] < d2[:, None], axis=1)  # cars nearer than each
            waiting = (jnp.abs(lay.conflict_s - st.s) < 8) & (st.ego_v < 2)
            hidden = jnp.sum(approaching & (nearer >= k_slots), axis=0)
            return new, (waiting, approaching.sum(0), hidden)

        return jax.lax.scan(body, state, None, length=env.max_steps)[1]

    waiting, approaching, hidden = (np.asarray(a) for a in run(key))
    return int(waiting.sum()), float(approaching[waiting].mean()), float(
        (hidden[waiting] > 0).mean())


def constant(a: float):
    return lambda st, k: jnp.full_like(st.s, a)


def policies_for(name: str, env) -> dict:
    """``{label: policy(state, key) -> [B]}``, the scripted gap policy under "gap"."""
    gap = (t.left_turn_gap_policy(env, t._conflict_table(env)) if name == "left_turn"
           else t.merge_gap_policy(env))
    return {"random N(0, 1)": lambda st, k: jax.random.normal(k, st.s.shape),
            "brake": lambda st, k: -jnp.ones_like(st.s),
            "gap": lambda st, k: gap(st),
            **{f"constant {a:+.2f}": constant(a) for a in CONSTANTS}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=1000)
    args = parser.parse_args()
    n, key = args.episodes, jax.random.key(22)
    for name in ("left_turn", "merge"):
        env = t.env_of(name)
        policies = policies_for(name, env)
        print(f"{name} ({n} episodes): crash / goal / mean return")
        for label, policy in policies.items():
            ret, crash, goal = rollout(env, policy, n, key)
            print(f"  {label:<22} {crash.mean():.2f} / {goal.mean():.2f} / {ret.mean():7.1f}")
        if name == "left_turn":
            steps, appr, share = hidden_approaching(env, policies["gap"], min(n, 256),
                                                    jax.random.key(3))
            print(f"  waiting at the stop line (gap policy, {steps} steps): {appr:.1f} approaching"
                  f" cars in range; a distance-only ranking would hide one in {share:.0%}")


if __name__ == "__main__":
    main()
