"""The paper's metrics and the across-env aggregates of the report, as small numpy functions.

Per run (Section 5 of the paper):

* ``average_episodic_reward``: mean return over every training episode (sample efficiency);
* ``final_reward``: mean return of the last 100 training episodes;
* ``curve_average``: mean over the run's iterations of the 100-episode moving average, the
  curve Baselines logs (``eprewmean``) and the paper's "average reward" (an average over the
  learning curve); it weights every iteration alike, where ``average_episodic_reward`` weights
  every episode alike (a run's many short early episodes count more there).

Across seeds, ``mean_std`` gives the mean and the sample standard deviation (``ddof=1``; NaN for
one seed). Between policies, ``improvement_percent`` is the paper's "% improvement", and
``percent_of`` its "SCN-L achieves 68% of the Linear policy".

Per task, SCN against MLP over seeds (``difference_interval``, ``permutation_p``): the
difference of the two means with a bootstrap 95% percentile interval (each side's seeds
resampled on their own) and the exact two-sided permutation p-value of that difference (every
split of the pooled seeds into two groups of the original sizes). Five seeds a side give at best
p = 2/252 = 0.008.

Learning curves (``learning_curve``, ``curve_band``): each seed's episodes are binned by the env
step at which they ended on a grid shared by all seeds; the band across seeds is +- one sample
standard deviation (not a confidence interval).

Across envs (``minmax_normalise``, ``iqm``, ``probability_of_improvement``, ``interval_estimate``):
scores are normalised per env by min-max over reference runs of that env
(``scn.experiments.report.aggregates`` says which), then aggregated with rliable's IQM and
probability of improvement, with 95% stratified-bootstrap percentile intervals from a fixed number
of replications and a fixed seed (reproducible).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from scn.errors import require

FINAL_EPISODES = 100
BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0


class MeanStd(NamedTuple):
    mean: float
    std: float  # sample std (ddof=1); NaN when n < 2
    n: int


# -- per run -----------------------------------------------------------------------------------
def final_reward(returns: Sequence[float], last: int = FINAL_EPISODES) -> float:
    """Mean return of the last ``last`` episodes (all of them when fewer); NaN for none."""
    r = np.asarray(returns, dtype=float)
    return float(r[-last:].mean()) if r.size else float("nan")


def average_episodic_reward(returns: Sequence[float]) -> float:
    """Mean return over every episode of the run; NaN for none."""
    r = np.asarray(returns, dtype=float)
    return float(r.mean()) if r.size else float("nan")


def curve_average(steps: Sequence[float], returns: Sequence[float],
                  iteration_ends: Sequence[float], window: int = FINAL_EPISODES) -> float:
    """Mean over iterations of the mean return of the last ``window`` episodes that had ended by
    the iteration's end (env step ``iteration_ends[k]``; ``steps``: the env step each episode
    ended at), as Baselines logs ``eprewmean`` once per update. Iterations before the first
    episode ended have no value and are left out (Baselines' ``safemean`` gives NaN there). NaN
    without episodes or iterations."""
    steps, r = np.asarray(steps, dtype=float), np.asarray(returns, dtype=float)
    ends = np.asarray(iteration_ends, dtype=float)
    if not r.size or not ends.size:
        return float("nan")
    cum = np.concatenate([[0.0], np.cumsum(r)])
    done = np.searchsorted(steps, ends, side="right")  # episodes ended by each iteration's end
    done = done[done > 0]
    if not done.size:
        return float("nan")
    first = np.maximum(done - window, 0)
    return float(((cum[done] - cum[first]) / (done - first)).mean())


# -- between policies --------------------------------------------------------------------------
def improvement_percent(scn: float, mlp: float) -> float:
    """``100 (scn - mlp) / |mlp|``: the paper's "% improvement" of SCN over the MLP baseline.

    The denominator is ``|mlp|`` so that the sign always says which is better: with a negative
    baseline (e.g. -200 vs SCN -100) a plain ``/ mlp`` would report an improvement as negative.
    NaN when ``mlp`` is 0 or either value is NaN.
    """
    if mlp == 0 or not np.isfinite(mlp) or not np.isfinite(scn):
        return float("nan")
    return float(100.0 * (scn - mlp) / abs(mlp))


def percent_of(x: float, ref: float) -> float:
    """``100 x / |ref|``: "x achieves P% of the performance of ref" (learned-structure tests).

    Meaningful for positive returns, as in the paper; NaN when ``ref`` is 0 or either is NaN.
    """
    if ref == 0 or not np.isfinite(ref) or not np.isfinite(x):
        return float("nan")
    return float(100.0 * x / abs(ref))


def degradation_percent(noisy: float, clean: float) -> float:
    """Share of the noise-free return lost under noise: ``100 (clean - noisy) / |clean|``.

    0 at noise std 0, positive when noise hurts, 100 when the return drops to 0.
    """
    if clean == 0 or not np.isfinite(clean) or not np.isfinite(noisy):
        return float("nan")
    return float(100.0 * (clean - noisy) / abs(clean))


# -- across seeds ------------------------------------------------------------------------------
def mean_std(values: Sequence[float]) -> MeanStd:
    """Mean and sample std (``ddof=1``) of per-seed values, ignoring NaN; NaN std for n < 2."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return MeanStd(float("nan"), float("nan"), 0)
    std = float(v.std(ddof=1)) if v.size > 1 else float("nan")
    return MeanStd(float(v.mean()), std, int(v.size))


# -- learning curves ---------------------------------------------------------------------------
def timestep_grid(max_timesteps: float, bins: int = 50) -> np.ndarray:
    """Bin edges ``[bins + 1]`` from 0 to ``max_timesteps`` shared by every seed of a panel."""
    if bins < 1 or not max_timesteps > 0:
        raise ValueError(f"need bins >= 1 and max_timesteps > 0, got {bins}, {max_timesteps}")
    return np.linspace(0.0, float(max_timesteps), bins + 1)


def learning_curve(timesteps: Sequence[float], returns: Sequence[float], edges: np.ndarray,
                   hold: bool = True) -> np.ndarray:
    """Mean return of the episodes that ended in each bin of the grid: ``[len(edges) - 1]``.

    Bin ``i`` holds episodes ending in ``(edges[i], edges[i + 1]]`` (the first bin also takes
    ``edges[0]``); episodes past the last edge are dropped. A bin in which no episode ended is
    NaN, or with ``hold`` takes the previous bin's value (ES logs a whole generation's episodes
    at one env-step count, so bins can be empty); bins before the first episode and after the
    last stay NaN (a shorter run's curve ends where it ends).
    """
    t = np.asarray(timesteps, dtype=float)
    r = np.asarray(returns, dtype=float)
    if t.shape != r.shape:
        raise ValueError(f"timesteps {t.shape} and returns {r.shape} differ in shape")
    nbins = len(edges) - 1
    idx = np.searchsorted(edges, t, side="left") - 1
    idx[t <= edges[0]] = 0
    keep = (idx >= 0) & (idx < nbins) & (t <= edges[-1])
    sums = np.bincount(idx[keep], weights=r[keep], minlength=nbins)
    counts = np.bincount(idx[keep], minlength=nbins)
    curve = np.full(nbins, np.nan)
    np.divide(sums, counts, out=curve, where=counts > 0)
    if hold and counts.any():
        last = int(np.flatnonzero(counts)[-1])
        for i in range(1, last):
            if counts[i] == 0:
                curve[i] = curve[i - 1]
    return curve


def curve_band(curves: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Across seeds ``[seeds, bins]``: per-bin mean, sample std (ddof=1) and seed count, NaN-aware.

    The plotted band is ``mean +- std`` (NaN, so no band, where fewer than 2 seeds have data).
    """
    c = np.atleast_2d(np.asarray(curves, dtype=float))
    n = np.isfinite(c).sum(axis=0)
    total = np.where(np.isfinite(c), c, 0.0).sum(axis=0)
    mean = np.full(c.shape[1], np.nan)
    np.divide(total, n, out=mean, where=n > 0)
    sq = np.where(np.isfinite(c), (c - mean) ** 2, 0.0).sum(axis=0)
    std = np.full(c.shape[1], np.nan)
    np.divide(sq, n - 1, out=std, where=n > 1)
    return mean, np.sqrt(std), n


# -- across envs -------------------------------------------------------------------------------
def minmax_normalise(scores: np.ndarray, low: float, high: float) -> np.ndarray:
    """``(x - low) / (high - low)``, with low / high the min / max over reference runs of that env.

    The reference runs then span [0, 1] in every env before envs are pooled; other scores may fall
    outside. An env whose reference runs all score the same (``high == low``) maps to 0.5.
    """
    x = np.asarray(scores, dtype=float)
    if not high > low:
        return np.full_like(x, 0.5)
    return (x - low) / (high - low)


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean (25% trimmed mean) over all runs and envs of ``[runs, envs]`` scores."""
    require("rliable", "report", "scn report")
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(scores, dtype=float)))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """P(X > Y) for ``[runs_x, envs]`` vs ``[runs_y, envs]`` scores, averaged over envs.

    Per env: the share of (run of X, run of Y) pairs in which X scores higher, a tie counting
    1/2 (the Mann-Whitney U statistic over ``runs_x * runs_y``). 1 when every run of X beats
    every run of Y, 0.5 when they are identical. Equal to rliable's
    ``metrics.probability_of_improvement`` (a unit test checks it), computed from pair counts
    because rliable's per-env ``scipy.stats.mannwhitneyu`` call makes a 2000-replication
    bootstrap take seconds.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"need [runs, envs] arrays over the same envs, got {x.shape}, {y.shape}")
    dx = x[:, None, :] - y[None, :, :]  # [runs_x, runs_y, envs]
    per_env = ((dx > 0).sum(axis=(0, 1)) + 0.5 * (dx == 0).sum(axis=(0, 1))) / dx[..., 0].size
    return float(per_env.mean())


PERMUTATION_EXACT_MAX = 200_000  # splits enumerated; more: a fixed-seed Monte Carlo estimate


def permutation_p(x: Sequence[float], y: Sequence[float], seed: int = BOOTSTRAP_SEED) -> float:
    """Two-sided permutation p-value of ``mean(x) - mean(y)``: the share of the splits of the
    pooled values into groups of ``len(x)`` and ``len(y)`` whose difference is at least as large
    in absolute value (the observed split included). Exact (every split) up to
    ``PERMUTATION_EXACT_MAX`` splits, else estimated from as many random ones; NaN when a side
    is empty."""
    from itertools import combinations
    from math import comb

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if not x.size or not y.size:
        return float("nan")
    pooled, n = np.concatenate([x, y]), x.size
    total = pooled.sum()
    if comb(pooled.size, n) <= PERMUTATION_EXACT_MAX:
        sums = np.array([pooled[list(c)].sum() for c in combinations(range(pooled.size), n)])
    else:
        rng = np.random.default_rng(seed)
        sums = np.array([pooled[rng.permutation(pooled.size)[:n]].sum()
                         for _ in range(PERMUTATION_EXACT_MAX)])
    diffs = sums / n - (total - sums) / y.size
    observed = abs(x.mean() - y.mean())
    return float((np.abs(diffs) >= observed - 1e-12 * max(1.0, observed)).mean())


def difference_interval(x: Sequence[float], y: Sequence[float], reps: int = BOOTSTRAP_REPS,
                        seed: int = BOOTSTRAP_SEED, size: float = 0.95) -> tuple[float, float]:
    """Bootstrap percentile interval of ``mean(x) - mean(y)``, each side resampled with
    replacement on its own ``reps`` times; NaNs when a side is empty."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if not x.size or not y.size:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    diffs = (x[rng.integers(x.size, size=(reps, x.size))].mean(1)
             - y[rng.integers(y.size, size=(reps, y.size))].mean(1))
    tail = 100 * (1 - size) / 2
    low, high = np.percentile(diffs, [tail, 100 - tail])
    return float(low), float(high)


class Interval(NamedTuple):
    estimate: float
    low: float
    high: float
    method: str


def _rliable_library():
    """``rliable.library`` or None: rliable 1.2.0 pins ``arch<8``, and arch 7 fails to import
    (a TypeError, not an ImportError) under pandas 3."""
    require("rliable", "report", "scn report")
    try:
        from rliable import library
    except Exception:
        return None
    return library


def interval_estimate(scores: np.ndarray | Sequence[np.ndarray], func: Callable[..., float],
                      reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED, size: float = 0.95,
                      backend: str = "auto") -> Interval:
    """Point estimate and stratified-bootstrap percentile interval of ``func(*scores)``.

    Args:
        scores: one ``[runs, envs]`` array, or several (e.g. X and Y for the probability of
            improvement), each resampled independently.
        func: the aggregate (``iqm``, ``probability_of_improvement``).
        reps: bootstrap replications (fixed, so results are reproducible).
        seed: seeds the resampling.
        size: coverage of the interval.
        backend: ``"rliable"`` (``rliable.library.get_interval_estimates``), ``"numpy"`` (the
            same resampling here: each env's runs are drawn with replacement, independently per
            env and per array, ``reps`` times; the interval is the percentiles of ``func`` over
            the replications), or ``"auto"``: rliable when its library imports, else numpy.
    """
    arrays = [np.asarray(scores, float)] if isinstance(scores, np.ndarray) else \
        [np.asarray(s, float) for s in scores]
    point = float(func(*arrays))
    library = None if backend == "numpy" else _rliable_library()
    if backend == "rliable" and library is None:
        raise RuntimeError("rliable.library does not import here (arch/pandas mismatch)")
    if library is not None:
        return _rliable_interval(library, arrays, func, reps, seed, size, point)
    rng = np.random.default_rng(seed)
    stats = np.empty(reps)
    for k in range(reps):
        resampled = [a[rng.integers(a.shape[0], size=a.shape), np.arange(a.shape[1])]
                     for a in arrays]
        stats[k] = func(*resampled)
    tail = 100 * (1 - size) / 2
    low, high = np.percentile(stats, [tail, 100 - tail])
    return Interval(point, float(low), float(high), "numpy stratified bootstrap, percentile")


def _rliable_interval(library, arrays, func, reps, seed, size, point) -> Interval:
    # rliable's resampling draws from numpy's global generator: seed it, then put it back
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        data = arrays[0] if len(arrays) == 1 else arrays
        _, intervals = library.get_interval_estimates(
            {"x": data}, lambda *a: np.array([func(*a)]), method="percentile", reps=reps,
            confidence_interval_size=size)
    finally:
        np.random.set_state(state)
    ci = np.asarray(intervals["x"], float).reshape(2)
    return Interval(point, float(ci[0]), float(ci[1]), "rliable stratified bootstrap, percentile")
