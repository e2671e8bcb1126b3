"""Baselines' VecNormalize semantics: running mean / variance (Chan et al. parallel merge),
observation normalisation and reward scaling, shared by trainers and inference.

``RunningMeanStd`` is a NamedTuple of arrays, so it is a JAX pytree (usable inside ``jit``), and
it works on numpy arrays in host loops alike: every function below runs on numpy and jax arrays
(array methods common to both, or the array's own namespace). The numba kernels of the host
rollout (``scn.trainers.host_kernels``) compute the same and are tested against these.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

EPSILON = 1e-8
"""VecNormalize's epsilon under the square root of the variance."""


class RunningMeanStd(NamedTuple):
    """Mean and (population) variance of everything seen so far, per feature.

    Attributes:
        mean: ``[*shape]``.
        var: ``[*shape]``.
        count: number of samples seen (starts at ``epsilon`` as in Baselines' VecNormalize).
    """

    mean: np.ndarray
    var: np.ndarray
    count: float

    @staticmethod
    def zeros(shape: tuple[int, ...], epsilon: float = 1e-4) -> RunningMeanStd:
        return RunningMeanStd(np.zeros(shape, np.float64), np.ones(shape, np.float64), epsilon)

    def update(self, x) -> RunningMeanStd:
        """Add a batch ``x: [N, *shape]`` (the JAX collector calls it every env step, in XLA;
        host loops keep ``scn.trainers.host_kernels.HostMeanStd`` in place instead)."""
        n = x.shape[0]
        if n == 1:
            b_mean, b_var = x[0], 0.0
        else:
            b_mean = x.sum(axis=0) / n
            b_var = ((x - b_mean) ** 2).sum(axis=0) / n
        return self.merge(RunningMeanStd(b_mean, b_var, n))

    def merge(self, other: RunningMeanStd) -> RunningMeanStd:
        """Statistics of the union of both sample sets."""
        total = self.count + other.count
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.count / total)
        m2 = self.var * self.count + other.var * other.count + delta * delta * (
            self.count * other.count / total)
        return RunningMeanStd(mean, m2 / total, total)

    def normalize(self, x, clip: float = 10.0, epsilon: float = EPSILON, min_var: float = 0.0):
        """``clip((x - mean) / sqrt(var + eps), -clip, clip)``; with ``min_var > 0`` the std is
        ``floored_stddev``'s ``sqrt(max(var, min_var))`` instead.

        The square root is written ``** 0.5``: numpy computes it as ``sqrt``, but XLA compiles
        it to a power, which rounds differently from ``stddev``'s ``sqrt``; recorded runs of the
        JAX collector depend on the last bit, so the two forms stay as they were.
        """
        if min_var > 0.0:
            return standardize(x, self.mean, floored_stddev(self.var, min_var), clip)
        return standardize(x, self.mean, (self.var + epsilon) ** 0.5, clip)

    def to_dict(self) -> dict:
        return {"mean": np.asarray(self.mean), "var": np.asarray(self.var),
                "count": float(self.count)}

    @staticmethod
    def from_dict(d: dict) -> RunningMeanStd:
        mean, var = np.asarray(d["mean"], np.float64), np.asarray(d["var"], np.float64)
        if mean.ndim == 0:  # scalar statistics stay Python floats (cheap per-step arithmetic)
            return RunningMeanStd(float(mean), float(var), float(d["count"]))
        return RunningMeanStd(mean, var, float(d["count"]))


def _namespace(x):
    """The array module of ``x``: jax.numpy for jax arrays, numpy otherwise (Python floats)."""
    space = getattr(x, "__array_namespace__", None)
    return np if space is None else space()


def stddev(var, epsilon: float = EPSILON):
    """``sqrt(var + epsilon)``: the divisor of the reward scaling and of frozen observation
    normalisers (``RunningMeanStd.normalize`` writes it ``** 0.5``, see there)."""
    return _namespace(var).sqrt(var + epsilon)


def floored_stddev(var, min_var: float):
    """``sqrt(max(var, min_var))``: OpenAI-ES's observation std (es-starter's ``RunningStat.std``
    floors the variance at 1e-2, so the std is at least 0.1). Near-constant features (contact
    forces) stay near zero after normalisation instead of being blown up to the clip."""
    xp = _namespace(var)
    return xp.sqrt(xp.maximum(var, min_var))


def standardize(x, mean, std, clip: float):
    """``clip((x - mean) / std, -clip, clip)``, with ``std`` from ``stddev`` (computed once where
    the statistics are frozen, as in an ES generation)."""
    return _clip((x - mean) / std, clip)


def _clip(z, clip: float):
    if isinstance(z, np.ndarray):  # np.minimum/maximum: a third of ndarray.clip's overhead
        return np.minimum(np.maximum(z, -clip), clip)
    return _namespace(z).clip(z, -clip, clip)


def observe(obs_rms: RunningMeanStd, obs, clip: float, min_var: float = 0.0):
    """VecNormalize's observation step: add the batch ``obs [N, *shape]`` to the statistics,
    then normalise it with the updated ones (``min_var > 0``: with the floored std). Returns
    ``(obs_rms, normalised obs)``."""
    obs_rms = obs_rms.update(obs)
    return obs_rms, obs_rms.normalize(obs, clip, min_var=min_var)


def scale_reward(ret_rms: RunningMeanStd, ret, reward, done, gamma: float, clip: float,
                 epsilon: float = EPSILON, reset: bool = True):
    """VecNormalize's reward step for one env step of ``N`` envs.

    The running discounted return ``ret [N]`` takes the step's ``reward [N]``, its statistics
    (scalar ``ret_rms``) take ``ret``, the reward is divided by their std and clipped, and
    ``ret`` restarts at 0 where the episode ended (``done [N]``), as it does in Baselines from
    ad219e2 (2018-09-06) on; ``reset=False``: it runs on into the next episode, as before.
    Dividing by the std of the discounted return, not of the reward, gives the returns the
    value function learns roughly unit scale. Returns ``(ret_rms, ret, scaled reward)``.
    """
    ret = ret * gamma + reward
    ret_rms = ret_rms.update(ret)
    scaled = _clip(reward / stddev(ret_rms.var, epsilon), clip)
    return ret_rms, (ret * (1.0 - done) if reset else ret), scaled
