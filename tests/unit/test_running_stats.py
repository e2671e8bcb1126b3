import jax
import jax.numpy as jnp
import numpy as np

from scn.running_stats import RunningMeanStd


def test_matches_numpy_over_batches():
    rng = np.random.default_rng(0)
    data = rng.normal([1.0, -2.0, 5.0], [0.5, 3.0, 1.0], (1000, 3))
    stats = RunningMeanStd.zeros((3,), epsilon=0.0 + 1e-12)
    for chunk in np.array_split(data, 7):
        stats = stats.update(chunk)
    np.testing.assert_allclose(stats.mean, data.mean(0), rtol=1e-9)
    np.testing.assert_allclose(stats.var, data.var(0), rtol=1e-6)
    np.testing.assert_allclose(stats.count, 1000, rtol=1e-9)


def test_merge_is_union():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(30, 2)), rng.normal(3.0, 2.0, size=(70, 2))
    empty = RunningMeanStd.zeros((2,), epsilon=1e-12)
    merged = empty.update(a).merge(empty.update(b))
    both = np.concatenate([a, b])
    np.testing.assert_allclose(merged.mean, both.mean(0), rtol=1e-6)
    np.testing.assert_allclose(merged.var, both.var(0), rtol=1e-6)


def test_normalize_and_jit():
    stats = RunningMeanStd(np.array([1.0]), np.array([4.0]), 10.0)
    np.testing.assert_allclose(stats.normalize(np.array([[3.0], [100.0]]), clip=10.0),
                               [[1.0], [10.0]], rtol=1e-6)
    jstats = jax.tree.map(jnp.asarray, stats)
    updated = jax.jit(lambda s, x: s.update(x))(jstats, jnp.ones((5, 1)))
    assert isinstance(updated, RunningMeanStd)
    np.testing.assert_allclose(updated.count, 15.0)
