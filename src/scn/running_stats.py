"""Running mean / variance (Chan et al. parallel merge), shared by trainers and inference.

A NamedTuple of arrays, so it is a JAX pytree (usable inside ``jit``) and works on numpy arrays
in host loops alike: every operation below uses array methods common to both.
"""

from __future__ import annotations

import math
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
        """Add a batch ``x: [N, *shape]``.

        Written with few array operations: host rollouts call it once per env step.
        """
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


class HostMeanStd:
    """``RunningMeanStd`` updated in place, for host loops that add a sample every env step.

    The same statistics (Chan's merge, written as Welford's update for one sample) without
    building new arrays: a host step's budget is a few microseconds, about one small numpy call
    each. Scalar statistics (``shape == ()``) are Python floats.
    """

    def __init__(self, rms: RunningMeanStd):
        self.scalar = np.ndim(rms.mean) == 0
        self.count = float(rms.count)
        if self.scalar:
            self.mean, self.m2 = float(rms.mean), float(rms.var) * self.count
        else:
            self.mean = np.array(rms.mean, np.float64)
            self.m2 = np.array(rms.var, np.float64) * self.count

    @property
    def var(self):
        return self.m2 / self.count

    def update(self, x: np.ndarray) -> None:
        """Add a batch ``x: [N, *shape]``."""
        n = x.shape[0]
        total = self.count + n
        if n == 1:
            x0 = float(x[0]) if self.scalar else x[0]
            delta = x0 - self.mean
            self.mean += delta / total  # in place for arrays
            self.m2 += delta * (x0 - self.mean)
        else:
            b_mean = x.mean(axis=0)
            delta = b_mean - self.mean
            b_m2 = ((x - b_mean) ** 2).sum(axis=0)
            if self.scalar:
                b_mean, delta, b_m2 = float(b_mean), float(delta), float(b_m2)
            self.m2 += b_m2 + delta * delta * (self.count * n / total)
            self.mean += delta * (n / total)
        self.count = total

    def normalize(self, x: np.ndarray, clip: float, epsilon: float = 1e-8) -> np.ndarray:
        """``RunningMeanStd.normalize`` of the current statistics."""
        std = math.sqrt(self.var + epsilon) if self.scalar else np.sqrt(self.var + epsilon)
        z = (x - self.mean) / std
        return np.minimum(np.maximum(z, -clip), clip)

    def snapshot(self) -> RunningMeanStd:
        """The current statistics as an immutable ``RunningMeanStd``."""
        mean = self.mean if self.scalar else self.mean.copy()
        return RunningMeanStd(mean, self.var, self.count)
