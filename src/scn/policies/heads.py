"""Action distributions for the three trainer families.

* ``DiagGaussian``: PPO / ACKTR on continuous actions; the mean comes from the policy network,
  the log-std is a state-independent parameter vector (init 0).
* ``Categorical``: PPO / ACKTR on discrete actions; logits from the policy network.
* Deterministic (ES): no distribution; the action is the network output clipped to the action
  space (``Policy.act``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

_LOG_2PI = float(np.log(2.0 * np.pi))


class DiagGaussian(NamedTuple):
    """Diagonal Gaussian over ``[..., act]`` with a shared ``log_std: [act]``."""

    mean: jax.Array
    log_std: jax.Array

    def sample(self, key: jax.Array) -> jax.Array:
        return self.mean + jnp.exp(self.log_std) * jax.random.normal(key, self.mean.shape)

    def log_prob(self, x: jax.Array) -> jax.Array:
        """Sum over action dims: ``[...]``."""
        z = (x - self.mean) * jnp.exp(-self.log_std)
        return jnp.sum(-0.5 * z**2 - self.log_std - 0.5 * _LOG_2PI, axis=-1)

    def entropy(self) -> jax.Array:
        ent = jnp.sum(self.log_std + 0.5 * (1.0 + _LOG_2PI))
        return jnp.broadcast_to(ent, self.mean.shape[:-1])

    def mode(self) -> jax.Array:
        return self.mean


class Categorical(NamedTuple):
    """Categorical over the last axis of ``logits: [..., n]``."""

    logits: jax.Array

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.categorical(key, self.logits, axis=-1)

    def log_prob(self, x: jax.Array) -> jax.Array:
        logp = jax.nn.log_softmax(self.logits, axis=-1)
        return jnp.take_along_axis(logp, x[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(self) -> jax.Array:
        logp = jax.nn.log_softmax(self.logits, axis=-1)
        return -jnp.sum(jnp.exp(logp) * logp, axis=-1)

    def mode(self) -> jax.Array:
        return jnp.argmax(self.logits, axis=-1)
