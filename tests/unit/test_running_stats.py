import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scn.running_stats import (
    EPSILON,
    RunningMeanStd,
    observe,
    scale_reward,
    standardize,
    stddev,
)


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


def _reference_reward_scaling(rewards, dones, gamma, clip, reset=True):
    """Baselines' VecNormalize reward scaling written out step by step, in float64; ``reset``:
    the running return restarts at episode ends (from ad219e2, 2018-09-06; before, it ran on)."""
    ret, stats, out = np.zeros(rewards.shape[1]), RunningMeanStd(0.0, 1.0, 1e-4), []
    for reward, done in zip(rewards, dones, strict=True):
        ret = ret * gamma + reward
        stats = stats.update(ret)
        out.append(np.clip(reward / np.sqrt(stats.var + 1e-8), -clip, clip))
        if reset:
            ret = np.where(done, 0.0, ret)
    return np.array(out), ret


@pytest.mark.parametrize("reset", [True, False])
def test_scale_reward_is_vecnormalize_on_numpy_and_under_jit(reset):
    rng = np.random.default_rng(4)
    steps, n, gamma, clip = 200, 3, 0.95, 0.5
    rewards = rng.normal(0.5, 3.0, (steps, n))
    dones = rng.random((steps, n)) < 0.05
    expected, expected_ret = _reference_reward_scaling(rewards, dones, gamma, clip, reset)
    if not reset:  # the two differ once an episode has ended
        assert not np.allclose(expected, _reference_reward_scaling(rewards, dones, gamma, clip)[0])
    stats, ret, got = RunningMeanStd(0.0, 1.0, 1e-4), np.zeros(n), []
    for reward, done in zip(rewards, dones, strict=True):
        stats, ret, scaled = scale_reward(stats, ret, reward, done, gamma, clip, reset=reset)
        got.append(scaled)
    np.testing.assert_allclose(np.array(got), expected, rtol=1e-12)
    np.testing.assert_allclose(ret, expected_ret, rtol=1e-12)
    assert (np.abs(expected) == clip).any() and dones.any()

    @jax.jit
    def run(rewards, dones):
        def step(c, x):
            stats, ret = c
            stats, ret, scaled = scale_reward(stats, ret, x[0], x[1], gamma, clip, reset=reset)
            return (stats, ret), scaled
        init = (RunningMeanStd(jnp.float32(0.0), jnp.float32(1.0), jnp.float32(1e-4)),
                jnp.zeros(n))
        return jax.lax.scan(step, init, (rewards, dones))

    (_, jret), jgot = run(jnp.asarray(rewards, jnp.float32), jnp.asarray(dones))
    np.testing.assert_allclose(np.asarray(jgot), expected, rtol=2e-4, atol=1e-5)
    np.testing.assert_allclose(np.asarray(jret), expected_ret, rtol=1e-4, atol=1e-4)


def test_observe_updates_then_normalises_with_the_new_statistics():
    x = np.random.default_rng(5).normal(2.0, 3.0, (6, 2))
    start = RunningMeanStd.zeros((2,))
    stats, z = observe(start, x, clip=1.0)
    for a, b in zip(stats, start.update(x), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(z, stats.normalize(x, 1.0))
    assert (np.abs(z) == 1.0).any()


def test_standardize_and_stddev_agree_with_normalize_on_numpy_and_jax():
    rng = np.random.default_rng(6)
    stats = RunningMeanStd(rng.normal(size=4), rng.uniform(0.1, 4.0, 4), 10.0)
    x = rng.normal(0.0, 5.0, (20, 4))
    z = standardize(x, stats.mean, stddev(stats.var), 2.0)
    np.testing.assert_array_equal(z, stats.normalize(x, 2.0))  # numpy: the same bits
    np.testing.assert_array_equal(z, np.clip((x - stats.mean) / np.sqrt(stats.var + 1e-8), -2, 2))
    jz = jax.jit(lambda x, m, v: standardize(x, m, stddev(v), 2.0))(
        jnp.asarray(x, jnp.float32), jnp.asarray(stats.mean, jnp.float32),
        jnp.asarray(stats.var, jnp.float32))
    np.testing.assert_allclose(np.asarray(jz), z, rtol=1e-5, atol=1e-6)
    assert stddev(3.0) == np.sqrt(3.0 + EPSILON)  # Python floats (host scalar statistics)
