"""Per-step policy call cost: the numpy inference path, the compiled (numba) forward of the PPO
host loop, and a jitted JAX call, batch 1 and 32.

Run: python benchmarks/inference.py [--repeats 20000]
Prints a markdown table (microseconds per call, median of 5 rounds) for docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from scn.policies import ActionSpace, InferencePolicy, make_policy, numpy_forward
from scn.trainers.host_kernels import PackedPolicy


def per_call_us(fn, x, t, repeats: int) -> float:
    fn(x, t)  # warm-up (and compile)
    rounds = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            fn(x, t)
        rounds.append((time.perf_counter() - start) / repeats * 1e6)
    return statistics.median(rounds)


def jax_host_call(jitted, params, obs: np.ndarray, t: np.ndarray) -> np.ndarray:
    """What a host loop pays for a jitted policy: numpy in, dispatch, numpy out."""
    return np.asarray(jitted(params, jnp.asarray(obs), t))


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        return f"{names[0]} x {len(names)}"
    except (OSError, IndexError):
        return platform.machine()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=20000)
    args = parser.parse_args()
    obs_dim, act_dim = 17, 6  # HalfCheetah-v5
    print(f"machine: {cpu_model()}, {jax.devices()[0].platform}, "
          f"jax {jax.__version__}, numpy {np.__version__}; obs {obs_dim}, act {act_dim}")
    print("| policy (ppo) | batch | InferencePolicy.raw us | bare numpy forward us "
          "| compiled forward us | jitted JAX us | jit / InferencePolicy |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for spec in ("scn-16", "mlp-64", "linear", "loco-16"):
        policy = make_policy(spec, "ppo", (obs_dim,), ActionSpace.box(act_dim))
        params = policy.init(jax.random.key(0))
        host = InferencePolicy(policy, params)
        bare = numpy_forward(policy, params)
        packed = PackedPolicy(policy, params)
        jitted = jax.jit(policy.apply)
        for batch in (1, 32):
            obs = np.random.default_rng(0).standard_normal((batch, obs_dim)).astype(np.float32)
            t = np.zeros(batch, np.float32)
            t_np = per_call_us(host.raw, obs, t, args.repeats)
            t_bare = per_call_us(bare, obs, t, args.repeats)
            t_packed = per_call_us(packed.forward, obs, t, args.repeats)
            jax_call = partial(jax_host_call, jitted, params)
            t_jax = per_call_us(jax_call, obs, t, args.repeats)
            print(f"| {spec} | {batch} | {t_np:.1f} | {t_bare:.1f} | {t_packed:.1f} | {t_jax:.1f} "
                  f"| {t_jax / t_np:.1f}x |")


if __name__ == "__main__":
    main()
