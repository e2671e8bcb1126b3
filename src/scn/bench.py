"""Raw simulation speed of any env id (``scn bench env``): random actions, no policy, no learning.

* JAX-native ids (``scn/...``): ``num_envs`` envs advanced by one jitted ``lax.scan`` of batched
  steps with auto-reset (what ``--backend jax`` training sees), after one warm-up call.
* Other ids: ``num_envs`` Gymnasium envs stepped in a Python loop (``gymnasium``), or one envpool
  instance (``envpool``), resetting finished episodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from scn.errors import ScnError

BenchBackend = Literal["auto", "gymnasium", "envpool", "jax"]


@dataclass(frozen=True)
class BenchResult:
    env_id: str
    backend: str
    num_envs: int
    steps: int  # env steps timed (num_envs x steps per env)
    seconds: float

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.seconds


def bench_env(env_id: str, num_envs: int = 1, steps: int = 1000, backend: BenchBackend = "auto",
              seed: int = 0) -> BenchResult:
    """Time ``steps`` steps of each of ``num_envs`` envs of ``env_id``."""
    from scn.envs import check_env_id, is_jax_env

    if num_envs < 1 or steps < 1:
        raise ScnError("num_envs and steps must be at least 1")
    check_env_id(env_id)
    if backend == "auto":
        backend = "jax" if is_jax_env(env_id) else "gymnasium"
    if backend == "jax":
        return _bench_jax(env_id, num_envs, steps, seed)
    if is_jax_env(env_id) and backend == "envpool":
        raise ScnError(f"{env_id} is JAX-native: use backend 'jax' or 'gymnasium'")
    return _bench_host(env_id, num_envs, steps, backend, seed)


def _bench_jax(env_id: str, num_envs: int, steps: int, seed: int) -> BenchResult:
    import jax
    import jax.numpy as jnp

    from scn.envs import is_jax_env, jax_env_ids, make_jax_env

    if not is_jax_env(env_id):
        raise ScnError(f"backend 'jax' needs a JAX-native env ({', '.join(jax_env_ids())})")
    env = make_jax_env(env_id)
    chunk = min(steps, 100)  # steps per jitted call

    @jax.jit
    def run(state, key):
        def body(c, _):
            state, key = c
            key, k_act, k_env = jax.random.split(key, 3)
            actions = jax.random.uniform(k_act, (num_envs, env.act_size), minval=env.action_low,
                                         maxval=env.action_high)
            state, _, reward, _, _ = env.autoreset_step_batch(
                state, actions, jax.random.split(k_env, num_envs))
            return (state, key), reward.sum()

        (state, key), rewards = jax.lax.scan(body, (state, key), None, length=chunk)
        return state, key, rewards.sum()

    key, k_reset = jax.random.split(jax.random.key(seed))
    state, _ = env.reset_batch(jax.random.split(k_reset, num_envs))
    state, key, r = run(state, key)  # compile and warm up
    jnp.asarray(r).block_until_ready()
    calls = max(1, steps // chunk)
    start = time.perf_counter()
    for _ in range(calls):
        state, key, r = run(state, key)
    r.block_until_ready()
    return BenchResult(env_id, "jax", num_envs, calls * chunk * num_envs,
                       time.perf_counter() - start)


def _bench_host(env_id: str, num_envs: int, steps: int, backend: str, seed: int) -> BenchResult:
    from scn.envs.vector import make_host_envs

    envs = make_host_envs(env_id, num_envs, seed, backend)
    try:
        rng = np.random.default_rng(seed)
        space = envs.action_space
        envs.reset()
        shape = (num_envs, *space.shape)
        if hasattr(space, "n"):
            actions = [rng.integers(space.n, size=num_envs) for _ in range(64)]
        else:
            actions = [rng.uniform(space.low, space.high, shape).astype(np.float32)
                       for _ in range(64)]
        for t in range(min(steps, 10)):  # warm up
            envs.step(actions[t % 64])
        start = time.perf_counter()
        for t in range(steps):
            envs.step(actions[t % 64])
        return BenchResult(env_id, backend, num_envs, steps * num_envs,
                           time.perf_counter() - start)
    finally:
        envs.close()


def bench_policy(spec: str, obs_dim: int, act_dim: int, batch: int = 1, algo: str = "ppo",
                 repeats: int = 2000) -> dict[str, float]:
    """Microseconds per policy call from a host loop: numpy inference vs a jitted JAX call."""
    import jax
    import jax.numpy as jnp

    from scn.policies import ActionSpace, InferencePolicy, make_policy

    if batch < 1 or repeats < 1:
        raise ScnError("batch and repeats must be at least 1")
    policy = make_policy(spec, algo, (obs_dim,), ActionSpace.box(act_dim))
    params = policy.init(jax.random.key(0))
    host = InferencePolicy(policy, params)
    jitted = jax.jit(policy.apply)
    obs = np.random.default_rng(0).standard_normal((batch, obs_dim)).astype(np.float32)
    t = np.zeros(batch, np.float32)

    def per_call(fn) -> float:
        fn()
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        return (time.perf_counter() - start) / repeats * 1e6

    numpy_us = per_call(lambda: host.raw(obs, t))
    jax_us = per_call(lambda: np.asarray(jitted(params, jnp.asarray(obs), t)))
    return {"policy": spec, "batch": batch, "numpy_us": numpy_us, "jax_us": jax_us}
