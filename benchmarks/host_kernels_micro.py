"""Warm per-call costs behind the PPO host step (docs/benchmarks.md, issue 3).

Run: taskset -c 0 .venv/bin/python benchmarks/host_kernels_micro.py
HalfCheetah-v5 sizes (17 obs, 6 actions), mlp-64, 1 env; microseconds per call, best of 5 rounds.
Also: an XLA:CPU float32 matmul's throughput at the update's shapes, in a jitted scan.
"""

from __future__ import annotations

import time
import timeit

import jax
import numba
import numpy as np

from scn.policies import ActionSpace, make_policy
from scn.running_stats import RunningMeanStd
from scn.trainers.host_kernels import (
    HostMeanStd,
    PackedPolicy,
    Rollout,
    _forward,
    _tanh,
    host_act,
    host_observe,
    host_settings,
    host_step,
)

OBS, ACT = 17, 6


def per_call_us(fn, n: int = 20000) -> float:
    fn()
    return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6


@numba.njit(cache=True)
def _nop(*args):
    return None


@numba.njit(cache=True)
def _libm_tanh(z):
    return np.tanh(z)


def xla_matmul_gflops(m: int, k: int, n: int, steps: int = 320) -> float:
    x = jax.random.normal(jax.random.key(0), (steps, m, k))
    w = jax.random.normal(jax.random.key(1), (k, n))
    run = jax.jit(lambda w: jax.lax.scan(lambda c, xi: (c + (xi @ w).sum(), None), 0.0, x)[0])
    run(w).block_until_ready()
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        run(w).block_until_ready()
        best = min(best, time.perf_counter() - start)
    return 2 * m * k * n * steps / best / 1e9


def main() -> None:
    policy = make_policy("mlp-64", "ppo", (OBS,), ActionSpace.box(ACT))
    packed = PackedPolicy(policy, policy.init(jax.random.key(0)))
    r = Rollout.allocate(policy, np.zeros((64, 1, ACT), np.float32))
    obs_stats = HostMeanStd(RunningMeanStd.zeros((OBS,)))
    ret_stats = HostMeanStd(RunningMeanStd(0.0, 1.0, 1e-4))
    ret, settings = np.zeros(1), host_settings(0.99, 10.0, 10.0, True, True)
    low, high = np.full(ACT, -1, np.float32), np.full(ACT, 1, np.float32)
    raw, reward, done = np.zeros((1, OBS)), np.zeros(1), np.zeros(1, bool)
    step_args = (5, raw, reward, done, *r, obs_stats.buf, ret_stats.buf, ret, packed.flat,
                 packed.layout, low, high, settings)
    x, t = np.zeros((1, OBS), np.float32), np.zeros(1, np.float32)
    out, hidden = np.zeros((1, ACT), np.float32), np.zeros((1, 64), np.float32)
    rows = {
        "host_step (the whole host step)": per_call_us(lambda: host_step(*step_args)),
        "  numba dispatch of its 19 arguments": per_call_us(lambda: _nop(*step_args)),
        "  host_observe (reward + obs)": per_call_us(lambda: host_observe(
            5, raw, reward, done, r.obs, r.rewards, r.dones, obs_stats.buf, ret_stats.buf, ret,
            settings)),
        "  host_act (forward + sampling)": per_call_us(lambda: host_act(
            5, r.obs, r.times, r.noise, r.actions, r.env_actions, packed.flat, packed.layout,
            low, high)),
        "  _forward (mlp-64)": per_call_us(lambda: _forward(x, t, packed.flat, packed.layout,
                                                             out)),
        "tanh of 64 values, rational (ours)": per_call_us(lambda: _tanh(hidden)),
        "tanh of 64 values, libm (np.tanh in numba)": per_call_us(lambda: _libm_tanh(hidden)),
        "numba dispatch of 1 argument": per_call_us(lambda: _nop(hidden)),
    }
    print("warm per-call costs, microseconds:")
    for name, us in rows.items():
        print(f"  {name:<46} {us:6.2f}")
    print("XLA:CPU float32 matmul in a jitted scan of 320, GFLOP/s:")
    for shape in ((64, 17, 64), (64, 64, 64), (2048, 64, 64)):
        print(f"  [{shape[0]}, {shape[1]}] @ [{shape[1]}, {shape[2]}]: "
              f"{xla_matmul_gflops(*shape):5.1f}")


if __name__ == "__main__":
    main()
