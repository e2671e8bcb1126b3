"""Shared by the trainers: GAE, the linear learning-rate schedule, explained variance, the
device mesh of data-parallel training, and the checkpointed-state restore that refuses another
layout.

Running mean / std lives in ``scn.running_stats`` (inference needs it too).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization
from jax.sharding import Mesh

from scn.errors import ScnError

DATA = "data"
"""The mesh axis data-parallel training splits its envs and minibatches across."""


def data_mesh(devices: int) -> Mesh:
    """The first ``devices`` XLA devices as a one-axis mesh (``DATA``)."""
    have = jax.devices()
    if devices > len(have):
        raise ScnError(f"--ppo.devices {devices}: JAX has {len(have)} {have[0].platform} "
                       f"device(s); on CPU set XLA_FLAGS=--xla_force_host_platform_device_count="
                       f"{devices} before JAX starts (scn train does)")
    return Mesh(np.array(have[:devices]), (DATA,))


def moments(x: jax.Array, axis: int | None = None, axis_name: str | None = None):
    """Mean and population variance of ``x`` over ``axis`` (all elements when None), and over
    the equal-sized shards of ``axis_name`` when given (inside ``shard_map``); two-pass."""
    mean = x.mean(axis)
    if axis_name is not None:
        mean = jax.lax.pmean(mean, axis_name)
    var = ((x - mean) ** 2).mean(axis)
    if axis_name is not None:
        var = jax.lax.pmean(var, axis_name)
    return mean, var


def gae(rewards: jax.Array, values: jax.Array, dones: jax.Array, last_value: jax.Array,
        gamma: float, gae_lambda: float) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation (Schulman et al. 2016), as in Baselines ppo2.

    ``dones[t]`` is 1 where the episode ended with the step taken at ``t``; the next value is then
    not bootstrapped (Baselines treats time-limit truncation as termination too).

    Args:
        rewards, values, dones: ``[T, N]``.
        last_value: ``[N]``, the value of the observation after the last step.
    Returns:
        ``(advantages, returns)``, each ``[T, N]``; ``returns = advantages + values``.
    """
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
    not_done = 1.0 - dones
    deltas = rewards + gamma * next_values * not_done - values

    def backward(carry, x):
        delta, nd = x
        carry = delta + gamma * gae_lambda * nd * carry
        return carry, carry

    _, adv = jax.lax.scan(backward, jnp.zeros_like(last_value), (deltas, not_done), reverse=True)
    return adv, adv + values


def linear_schedule(initial: float, steps_per_update: int, num_updates: int, anneal: bool = True):
    """Baselines' annealing: ``lr = initial * (1 - update / num_updates)``, constant per update.

    ``count`` is the optimiser step (one per minibatch); update ``k`` (0-based) covers optimiser
    steps ``[k * steps_per_update, (k + 1) * steps_per_update)``.
    """

    def schedule(count):
        if not anneal:
            return jnp.asarray(initial, jnp.float32)
        update = count // steps_per_update
        return initial * (1.0 - update / num_updates)

    return schedule


def explained_variance(pred: jax.Array, target: jax.Array,
                       axis_name: str | None = None) -> jax.Array:
    """``1 - Var[target - pred] / Var[target]``; 0 when the target is constant."""
    var, residual = moments(target, axis_name=axis_name)[1], moments(target - pred,
                                                                     axis_name=axis_name)[1]
    return jnp.where(var == 0, 0.0, 1.0 - residual / jnp.where(var == 0, 1.0, var))


def restore_layout(template, saved: dict, where) -> Any:
    """``serialization.from_state_dict`` that refuses a state of another layout (a checkpoint
    written by an scn version whose optimizer or networks differ) instead of half-loading it."""
    shapes = lambda tree: [np.shape(x) for x in jax.tree.leaves(tree)]  # noqa: E731
    try:
        restored = serialization.from_state_dict(template, saved)
        same = (jax.tree.structure(restored) == jax.tree.structure(template)
                and shapes(restored) == shapes(template))
    except (ValueError, KeyError, TypeError):
        same = False
    if not same:
        raise ScnError(f"the trainer state in {where} does not match this version's layout "
                       "(written by another scn version?); it cannot be resumed: start a new run")
    return restored
