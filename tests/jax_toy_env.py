"""A tiny JAX-native env with the functional API of ``scn.envs.driving`` (for collector tests).

A point mass on a line must reach the origin: state position and velocity, action = acceleration
in [-1, 1], reward = -|x| per step, +10 and the episode ends within 0.05 of the origin at low
speed; time limit ``max_steps``. Noise on the dynamics from a per-env key.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp


class State(NamedTuple):
    x: jax.Array
    v: jax.Array
    t: jax.Array
    key: jax.Array


class PointMass:
    obs_size, act_size, action_low, action_high, dt, max_steps = 3, 1, -1.0, 1.0, 0.1, 50

    def reset(self, key):
        key, sub = jax.random.split(key)
        x = jax.random.uniform(sub, (), minval=-2.0, maxval=2.0)
        s = State(x, jnp.float32(0.0), jnp.int32(0), key)
        return s, self._obs(s)

    def _obs(self, s):
        return jnp.stack([s.x, s.v, s.t / self.max_steps]).astype(jnp.float32)

    def step(self, s, action):
        a = jnp.clip(jnp.nan_to_num(action[0]), -1.0, 1.0)
        key, sub = jax.random.split(s.key)
        v = s.v + self.dt * a + 0.01 * jax.random.normal(sub)
        x = s.x + self.dt * v
        t = s.t + 1
        goal = (jnp.abs(x) < 0.05) & (jnp.abs(v) < 0.2)
        truncated = (t >= self.max_steps) & ~goal
        s = State(x, v, t, key)
        reward = -jnp.abs(x) + 10.0 * goal
        info = {"goal": goal, "crash": jnp.zeros((), bool), "truncated": truncated,
                "progress": -jnp.abs(x)}
        return s, self._obs(s), reward, goal | truncated, info

    def reset_batch(self, keys):
        return jax.vmap(self.reset)(keys)

    def step_batch(self, s, actions):
        return jax.vmap(self.step)(s, actions)

    def autoreset_step(self, s, action, key):
        s, obs, r, done, info = self.step(s, action)
        s0, obs0 = self.reset(key)
        s = jax.tree.map(lambda a, b: jnp.where(done, a, b), s0, s)
        return s, jnp.where(done, obs0, obs), r, done, info

    def autoreset_step_batch(self, s, actions, keys):
        return jax.vmap(self.autoreset_step)(s, actions, keys)


def make_point_mass(**kwargs):
    return PointMass()
