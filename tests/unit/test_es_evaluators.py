"""Mirrored members, perturbations from seeds, and the observation-statistics merge."""

import numpy as np
import pytest

from scn.running_stats import RunningMeanStd
from scn.trainers.es import merge_obs_stats
from scn.trainers.evaluators import (
    MemberResults,
    MemberRunner,
    ObsNormalizer,
    SerialEvaluator,
    Task,
    member_thetas,
    perturbation,
    split_members,
)


def make_task(n, h=3, record=None, seed=0, obs_dim=3):
    rng = np.random.default_rng(seed)
    return Task(rng.standard_normal(n).astype(np.float32), 0.1, rng.integers(2**31, size=h),
                rng.integers(2**31, size=h), np.ones(2 * h, bool) if record is None else record,
                np.zeros(obs_dim), np.ones(obs_dim), 5.0)


def test_perturbations_are_reproducible_from_seeds():
    np.testing.assert_array_equal(perturbation(42, 10), perturbation(42, 10))
    assert not np.array_equal(perturbation(42, 10), perturbation(43, 10))
    assert perturbation(1, 5).dtype == np.float32


def test_split_members_keeps_mirrored_pairs_together():
    chunks = split_members(10, 3)
    assert sorted(np.concatenate(chunks).tolist()) == list(range(10))
    for c in chunks:
        pos = sorted(m for m in c if m < 5)
        assert sorted(m - 5 for m in c if m >= 5) == pos


def test_mirrored_members_are_theta_plus_minus_sigma_eps():
    runner = MemberRunner("Pendulum-v1", "linear")
    task = make_task(runner.num_params)
    captured = {}
    original = runner._stacked_params

    def spy(thetas):
        captured["thetas"] = thetas.copy()
        return original(thetas)

    runner._stacked_params = spy
    res = runner.run(task, np.arange(6))
    thetas = captured["thetas"]
    for i, seed in enumerate(task.noise_seeds):
        eps = perturbation(seed, runner.num_params)
        np.testing.assert_allclose(thetas[i], task.theta + np.float32(0.1) * eps, rtol=1e-6)
        np.testing.assert_allclose(thetas[i + 3], task.theta - np.float32(0.1) * eps, rtol=1e-6)
    np.testing.assert_allclose(thetas[:3] + thetas[3:], np.tile(2 * task.theta, (3, 1)),
                               rtol=1e-5, atol=1e-6)
    assert res.lengths.tolist() == [200] * 6  # Pendulum's time limit


def test_runner_results_do_not_depend_on_the_subset():
    ev = SerialEvaluator("Hopper-v5", "scn-16")
    task = make_task(ev.runner.num_params, h=4, seed=3, obs_dim=11)
    full = ev.evaluate(task)
    part = ev.runner.run(task, np.array([1, 5]))
    np.testing.assert_array_equal(part.returns, full.returns[[1, 5]])
    np.testing.assert_array_equal(part.lengths, full.lengths[[1, 5]])


def test_action_noise_is_each_members_own_and_does_not_depend_on_the_subset():
    """es-starter's training-rollout action noise: it changes the returns, and a member's noise
    stream is its own (seeded by its episode seed and index), so any split of the population
    over workers plays the same episodes."""
    import dataclasses

    ev = SerialEvaluator("Hopper-v5", "scn-16")
    task = dataclasses.replace(make_task(ev.runner.num_params, h=4, seed=3, obs_dim=11),
                               action_noise=0.05)
    full = ev.evaluate(task)
    part = ev.runner.run(task, np.array([6, 1]))
    np.testing.assert_array_equal(part.returns, full.returns[[6, 1]])
    quiet = ev.evaluate(dataclasses.replace(task, action_noise=0.0))
    assert not np.array_equal(quiet.returns, full.returns)
    ev.close()


def test_obs_stats_merge_equals_stats_of_recorded_observations():
    rng = np.random.default_rng(0)
    per_member = [rng.normal(2.0, 3.0, (n, 3)) for n in (5, 0, 7, 4)]
    res = MemberResults(
        members=np.arange(4), returns=np.zeros(4), lengths=np.zeros(4, np.int64),
        obs_count=np.array([len(x) for x in per_member], float),
        obs_sum=np.stack([x.sum(0) for x in per_member]),
        obs_sumsq=np.stack([(x * x).sum(0) for x in per_member]))
    merged = merge_obs_stats(RunningMeanStd.zeros((3,), epsilon=1e-12), res)
    everything = np.concatenate(per_member)
    np.testing.assert_allclose(merged.mean, everything.mean(0), rtol=1e-9)
    np.testing.assert_allclose(merged.var, everything.var(0), rtol=1e-7)
    assert merged.count == pytest.approx(len(everything))


def test_recorded_members_count_their_steps():
    runner = MemberRunner("Pendulum-v1", "linear")
    record = np.array([True, False, False, False, True, False])
    res = runner.run(make_task(runner.num_params, record=record), np.arange(6))
    assert res.obs_count.tolist() == [200, 0, 0, 0, 200, 0]
    assert np.all(res.obs_sum[[1, 2, 3, 5]] == 0) and np.all(res.obs_sumsq[0] > 0)


def test_concat_sorts_by_member():
    a = MemberResults(np.array([2, 0]), np.array([20.0, 0.0]), np.array([2, 0]),
                      np.zeros(2), np.zeros((2, 1)), np.zeros((2, 1)))
    b = MemberResults(np.array([1]), np.array([10.0]), np.array([1]), np.zeros(1),
                      np.zeros((1, 1)), np.zeros((1, 1)))
    out = MemberResults.concat([a, b])
    assert out.members.tolist() == [0, 1, 2] and out.returns.tolist() == [0.0, 10.0, 20.0]


def test_member_thetas_are_mirrored_and_do_not_depend_on_the_subset():
    task = make_task(50, h=4, seed=2)
    everyone = member_thetas(task, np.arange(8))
    assert everyone.dtype == np.float32 and everyone.shape == (8, 50)
    for i, seed in enumerate(task.noise_seeds):
        step = np.float32(0.1) * perturbation(seed, 50)
        np.testing.assert_array_equal(everyone[i], task.theta + step)
        np.testing.assert_array_equal(everyone[i + 4], task.theta - step)
    np.testing.assert_array_equal(member_thetas(task, np.array([6, 1])), everyone[[6, 1]])


def test_obs_normalizer_is_es_starters_floored_standardisation_on_numpy_and_jax():
    """``clip((obs - mean) / sqrt(max(var, 1e-2)))``: a near-constant feature (var 1e-6, a
    contact force at rest) is divided by 0.1, not by 1e-3."""
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(1)
    mean, var = rng.normal(size=4), np.concatenate([rng.uniform(0.1, 3.0, 3), [1e-6]])
    obs = rng.normal(0.0, 4.0, (10, 4))
    obs[:, 3] = mean[3] + 1e-3
    z = ObsNormalizer.of(mean, var, 1.5, 1e-2)(obs)
    np.testing.assert_array_equal(
        z, np.clip((obs - mean) / np.sqrt(np.maximum(var, 1e-2)), -1.5, 1.5))
    assert (np.abs(z[:, :3]) == 1.5).any()
    np.testing.assert_allclose(z[:, 3], 1e-2)  # VecNormalize's std would give 1.0 here
    jz = jax.jit(lambda o, m, v, c: ObsNormalizer.of(m, v, c, 1e-2)(o))(
        jnp.asarray(obs, jnp.float32), jnp.asarray(mean, jnp.float32),
        jnp.asarray(var, jnp.float32), 1.5)
    np.testing.assert_allclose(np.asarray(jz), z, rtol=1e-4, atol=1e-5)
