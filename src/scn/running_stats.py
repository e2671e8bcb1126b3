"""Running mean / variance (Chan et al. parallel merge), shared by trainers and inference.

A NamedTuple of arrays, so it is a JAX pytree (usable inside ``jit``) and works on numpy arrays
in host loops alike: every operation below uses array methods common to both.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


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

    def normalize(self, x, clip: float = 10.0, epsilon: float = 1e-8):
        """``clip((x - mean) / sqrt(var + eps), -clip, clip)``."""
        z = (x - self.mean) / (self.var + epsilon) ** 0.5
        if isinstance(z, np.ndarray):  # np.minimum/maximum: a third of ndarray.clip's overhead
            return np.minimum(np.maximum(z, -clip), clip)
        return z.clip(-clip, clip)

    def to_dict(self) -> dict:
        return {"mean": np.asarray(self.mean), "var": np.asarray(self.var),
                "count": float(self.count)}

    @staticmethod
    def from_dict(d: dict) -> RunningMeanStd:
        mean, var = np.asarray(d["mean"], np.float64), np.asarray(d["var"], np.float64)
        if mean.ndim == 0:  # scalar statistics stay Python floats (cheap per-step arithmetic)
            return RunningMeanStd(float(mean), float(var), float(d["count"]))
        return RunningMeanStd(mean, var, float(d["count"]))
