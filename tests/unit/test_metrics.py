"""The report's metrics against values worked out by hand."""

import math

import numpy as np
import pytest

from scn.experiments import metrics
from scn.experiments.metrics import (
    curve_band,
    learning_curve,
    mean_std,
    minmax_normalise,
    timestep_grid,
)

nan = float("nan")


def test_final_and_average_reward():
    returns = list(range(1, 151))  # 1..150
    assert metrics.final_reward(returns) == 100.5  # mean of 51..150
    assert metrics.average_episodic_reward(returns) == 75.5
    assert metrics.final_reward([2.0, 4.0]) == 3.0  # fewer than 100: all of them
    assert metrics.final_reward([1.0, 2.0, 3.0], last=2) == 2.5
    assert math.isnan(metrics.final_reward([]))
    assert math.isnan(metrics.average_episodic_reward([]))


@pytest.mark.parametrize(
    ("scn", "mlp", "expected"),
    [(150.0, 100.0, 50.0), (50.0, 100.0, -50.0), (-100.0, -200.0, 50.0), (-300.0, -200.0, -50.0),
     (50.0, -100.0, 150.0), (100.0, 100.0, 0.0)],
)
def test_improvement_percent_divides_by_abs_mlp(scn, mlp, expected):
    assert metrics.improvement_percent(scn, mlp) == pytest.approx(expected)


def test_percentages_undefined_for_zero_or_nan_reference():
    assert math.isnan(metrics.improvement_percent(1.0, 0.0))
    assert math.isnan(metrics.improvement_percent(nan, 1.0))
    assert math.isnan(metrics.percent_of(1.0, 0.0))
    assert metrics.percent_of(68.0, 100.0) == pytest.approx(68.0)
    assert metrics.percent_of(9.0, -100.0) == pytest.approx(9.0)


def test_degradation_percent():
    assert metrics.degradation_percent(90.0, 100.0) == pytest.approx(10.0)
    assert metrics.degradation_percent(100.0, 100.0) == 0.0
    assert metrics.degradation_percent(0.0, 100.0) == pytest.approx(100.0)
    assert metrics.degradation_percent(-150.0, -100.0) == pytest.approx(50.0)


def test_mean_std_is_sample_std_ignoring_nan():
    assert mean_std([1.0, 2.0, 3.0]) == (2.0, 1.0, 3)
    assert mean_std([300.0, 500.0]).std == pytest.approx(math.sqrt(2) * 100)
    m = mean_std([5.0, nan])
    assert (m.mean, m.n) == (5.0, 1) and math.isnan(m.std)
    empty = mean_std([])
    assert empty.n == 0 and math.isnan(empty.mean)


def test_timestep_grid():
    np.testing.assert_array_equal(timestep_grid(100, 4), [0, 25, 50, 75, 100])
    with pytest.raises(ValueError):
        timestep_grid(0, 4)


def test_learning_curve_bins_by_episode_end():
    edges = timestep_grid(100, 4)  # (0,25] (25,50] (50,75] (75,100]
    curve = learning_curve([0, 10, 25, 30, 60, 100, 120], [1, 2, 3, 4, 5, 6, 99], edges)
    # t=0 and t=25 fall in the first bin; t=120 is past the grid and dropped
    np.testing.assert_allclose(curve, [2.0, 4.0, 5.0, 6.0])


def test_learning_curve_holds_gaps_but_not_the_ends():
    edges = timestep_grid(100, 5)  # bins of 20
    held = learning_curve([30, 70], [1.0, 5.0], edges)
    np.testing.assert_allclose(held, [nan, 1.0, 1.0, 5.0, nan])
    raw = learning_curve([30, 70], [1.0, 5.0], edges, hold=False)
    np.testing.assert_allclose(raw, [nan, 1.0, nan, 5.0, nan])
    assert np.isnan(learning_curve([], [], edges)).all()


def test_curve_band_across_seeds():
    mean, std, n = curve_band(np.array([[1.0, 2.0, nan], [3.0, nan, nan]]))
    np.testing.assert_allclose(mean, [2.0, 2.0, nan])
    np.testing.assert_allclose(std, [math.sqrt(2), nan, nan])
    np.testing.assert_array_equal(n, [2, 1, 0])


def test_minmax_normalise():
    np.testing.assert_allclose(minmax_normalise(np.array([50.0, 500.0, 275.0]), 50, 500),
                               [0.0, 1.0, 0.5])
    np.testing.assert_allclose(minmax_normalise(np.array([3.0, 3.0]), 3, 3), [0.5, 0.5])


def test_iqm_trims_a_quarter_each_side():
    # 8 scores: drop the 2 lowest and 2 highest, mean of the middle 4
    scores = np.array([[0.0, 100.0], [1.0, 2.0], [3.0, 4.0], [-50.0, 5.0]])
    assert metrics.iqm(scores) == pytest.approx((1 + 2 + 3 + 4) / 4)
    assert metrics.iqm(np.array([[0.0, 0.4], [5 / 9, 1.0]])) == pytest.approx((0.4 + 5 / 9) / 2)


def test_probability_of_improvement():
    x = np.array([[300.0, 90.0], [500.0, 110.0]])  # [runs, envs]
    y = np.array([[200.0, 100.0], [200.0, 140.0]])
    # env 0: X wins all 4 pairs; env 1: X wins 1 of 4 (110 > 100)
    assert metrics.probability_of_improvement(x, y) == pytest.approx((1.0 + 0.25) / 2)
    assert metrics.probability_of_improvement(x + 1000, y) == 1.0
    assert metrics.probability_of_improvement(y, y + 1000) == 0.0
    assert metrics.probability_of_improvement(x, x) == 0.5
    assert metrics.probability_of_improvement(np.ones((3, 2)), np.ones((2, 2))) == 0.5  # ties


def test_probability_of_improvement_equals_rliable():
    rliable_metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(3)
    x = rng.integers(0, 5, size=(5, 4)).astype(float)  # small ints: many ties
    y = rng.integers(0, 5, size=(3, 4)).astype(float)
    assert metrics.probability_of_improvement(x, y) == pytest.approx(
        rliable_metrics.probability_of_improvement(x, y))


def test_bootstrap_interval_is_reproducible():
    scores = np.random.default_rng(0).normal(size=(5, 3))
    a = metrics.interval_estimate(scores, metrics.iqm, reps=300, seed=7)
    b = metrics.interval_estimate(scores, metrics.iqm, reps=300, seed=7)
    c = metrics.interval_estimate(scores, metrics.iqm, reps=300, seed=8)
    assert a == b
    assert (a.low, a.high) != (c.low, c.high)
    assert a.low <= a.estimate <= a.high and a.low < a.high
    assert a.estimate == metrics.iqm(scores)


def test_bootstrap_does_not_touch_global_numpy_state():
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    metrics.interval_estimate(np.ones((3, 2)), metrics.iqm, reps=50, seed=1)
    assert np.random.random() == expected


def test_bootstrap_of_constant_scores_has_zero_width():
    ci = metrics.interval_estimate(np.full((4, 3), 0.25), metrics.iqm, reps=100, backend="numpy")
    assert (ci.estimate, ci.low, ci.high) == (0.25, 0.25, 0.25)


def test_bootstrap_probability_of_improvement_when_dominating():
    x, y = np.full((3, 2), 2.0), np.array([[0.0, 1.0], [1.0, 0.5], [0.2, 0.1]])
    ci = metrics.interval_estimate([x, y], metrics.probability_of_improvement, reps=200)
    assert (ci.estimate, ci.low, ci.high) == (1.0, 1.0, 1.0)


def test_numpy_bootstrap_resamples_runs_within_each_env():
    # env 0 runs are all 0, env 1 runs all 1: any within-env resample keeps each env's values,
    # so the mean is exactly 0.5 in every replication (resampling across envs would not be)
    scores = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    ci = metrics.interval_estimate(scores, lambda s: float(s.mean()), reps=200, backend="numpy")
    assert (ci.low, ci.high) == (0.5, 0.5)


def test_rliable_and_numpy_bootstraps_agree():
    if metrics._rliable_library() is None:
        pytest.skip("rliable.library does not import here (rliable 1.2.0 needs arch<8: pandas<3)")
    scores = np.random.default_rng(1).normal(size=(6, 3))
    a = metrics.interval_estimate(scores, metrics.iqm, reps=2000, backend="rliable")
    b = metrics.interval_estimate(scores, metrics.iqm, reps=2000, backend="numpy")
    assert a.method.startswith("rliable") and b.method.startswith("numpy")
    assert a.low == pytest.approx(b.low, abs=0.1) and a.high == pytest.approx(b.high, abs=0.1)
    assert a == metrics.interval_estimate(scores, metrics.iqm, reps=2000, backend="rliable")


def test_curve_average_is_the_mean_of_the_logged_100_episode_means():
    # episodes end at 10, 20, 30 with returns 1, 2, 3; iterations end at 5 (no episode yet:
    # left out, as Baselines' safemean's NaN), 15, 25 and 35
    assert metrics.curve_average([10, 20, 30], [1, 2, 3], [5, 15, 25, 35]) == pytest.approx(
        (1 + 1.5 + 2) / 3)
    # the window: the last 2 episodes only
    assert metrics.curve_average([10, 20, 30], [1, 2, 3], [35], window=2) == pytest.approx(2.5)
    # every iteration weighs alike where the episode mean weighs every episode alike: 90 short
    # early episodes of 0, then 10 long ones of 100, one per iteration (a 5-episode window:
    # 20, 40, 60, 80, then 100 six times)
    steps = list(range(1, 91)) + [100 * k for k in range(1, 11)]
    returns = [0.0] * 90 + [100.0] * 10
    ends = [100 * k for k in range(1, 11)]
    assert metrics.average_episodic_reward(returns) == pytest.approx(10.0)
    assert metrics.curve_average(steps, returns, ends, window=5) == pytest.approx(80.0)
    assert math.isnan(metrics.curve_average([], [], [10]))
    assert math.isnan(metrics.curve_average([10], [1], []))
    assert math.isnan(metrics.curve_average([10], [1], [5]))


def test_permutation_p_is_exact_over_every_split():
    # 5 against 5, fully separated: 2 of the C(10, 5) = 252 splits are as extreme
    assert metrics.permutation_p([1, 2, 3, 4, 5], [6, 7, 8, 9, 10]) == pytest.approx(2 / 252)
    assert metrics.permutation_p([6, 7, 8, 9, 10], [1, 2, 3, 4, 5]) == pytest.approx(2 / 252)
    assert metrics.permutation_p([1.0, 2.0], [1.0, 2.0]) == 1.0
    # {3, 5} vs {2, 2}: the splits' |differences| 2, 1, 1, 1, 1, 2 of which 2 reach 2
    assert metrics.permutation_p([3, 5], [2, 2]) == pytest.approx(1 / 3)
    assert math.isnan(metrics.permutation_p([], [1.0]))


def test_permutation_p_estimates_when_there_are_too_many_splits(monkeypatch):
    rng = np.random.default_rng(0)
    x, y = rng.normal(0.0, 1.0, 8), rng.normal(1.0, 1.0, 8)
    exact = metrics.permutation_p(x, y)
    monkeypatch.setattr(metrics, "PERMUTATION_EXACT_MAX", 5000)
    estimate = metrics.permutation_p(x, y)
    assert estimate != exact and estimate == pytest.approx(exact, abs=0.02)
    assert metrics.permutation_p(x, y) == estimate  # a fixed seed


def test_difference_interval():
    low, high = metrics.difference_interval([3.0, 5.0], [2.0, 2.0])
    assert (low, high) == (1.0, 3.0)  # SCN's resampled means 3, 4, 5; MLP's always 2
    assert metrics.difference_interval([1.0] * 4, [0.5] * 3) == (0.5, 0.5)
    low, high = metrics.difference_interval([1, 2, 3, 4, 5], [3, 4, 5, 6, 7])
    assert low < -2 < high
    assert metrics.difference_interval([1, 2, 3], [4, 5]) == metrics.difference_interval(
        [1, 2, 3], [4, 5])
    assert all(math.isnan(v) for v in metrics.difference_interval([], [1.0]))
