"""The compiled host-loop kernels against plain numpy / JAX references."""

import jax
import numpy as np
import pytest

from scn.policies import ActionSpace, make_policy, numpy_forward
from scn.running_stats import RunningMeanStd, observe, scale_reward
from scn.trainers.host_kernels import (
    HostMeanStd,
    PackedPolicy,
    Rollout,
    _tanh,
    host_act,
    host_act_categorical,
    host_observe,
    host_settings,
    host_step,
)

OBS, ACT = 5, 3


def policy_and_params(spec, action=None, seed=0):
    policy = make_policy(spec, "ppo", (OBS,), action or ActionSpace.box(ACT, -0.5, 0.5))
    params = policy.init(jax.random.key(seed))
    # non-zero biases and log-std, so every parameter shows up in the output
    params = jax.tree.map(lambda p: p + 0.3 * jax.random.normal(jax.random.key(seed + 1),
                                                                 p.shape), params)
    return policy, params


def test_tanh_matches_libm():
    z = np.linspace(-12, 12, 100_001, dtype=np.float32)[None]
    np.testing.assert_allclose(_tanh(z.copy()), np.tanh(z), atol=1e-6, rtol=0)
    tiny = np.array([[1e-5, -3e-4, 0.0]], np.float32)
    np.testing.assert_array_equal(_tanh(tiny.copy()), tiny)


@pytest.mark.parametrize("spec", ["mlp-64", "scn-16", "linear", "loco-4", "mlp-8x4x8"])
@pytest.mark.parametrize("batch", [1, 3])
def test_packed_forward_matches_numpy_and_jax(spec, batch):
    policy, params = policy_and_params(spec)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(batch, OBS)).astype(np.float32)
    times = rng.uniform(0, 5, batch).astype(np.float32)
    got = PackedPolicy(policy, params).forward(obs, times)
    np.testing.assert_allclose(got, numpy_forward(policy, params)(obs, times), atol=2e-6)
    np.testing.assert_allclose(got, np.asarray(policy.apply(params, obs, times)), atol=2e-6)


@pytest.mark.parametrize("spec", ["mlp-64", "scn-16", "loco-4"])
def test_gaussian_actions_and_clipped_env_copy(spec):
    policy, params = policy_and_params(spec)
    packed = PackedPolicy(policy, params)
    rng = np.random.default_rng(1)
    noise = rng.standard_normal((4, 2, ACT)).astype(np.float32)
    r = Rollout.allocate(policy, noise)
    r.obs[:] = rng.normal(size=r.obs.shape)
    r.times[:] = rng.uniform(0, 3, r.times.shape)
    low, high = np.full(ACT, -0.5, np.float32), np.full(ACT, 0.5, np.float32)
    for t in range(4):
        host_act(t, r.obs, r.times, r.noise, r.actions, r.env_actions, packed.flat,
                 packed.layout, low, high)
    mean = np.asarray(policy.apply(params, r.obs[:4].reshape(8, OBS), r.times[:4].reshape(8)))
    std = np.exp(np.asarray(params["params"]["log_std"]))
    expected = mean.reshape(4, 2, ACT) + std * noise
    np.testing.assert_allclose(r.actions, expected, atol=1e-5)
    np.testing.assert_allclose(r.env_actions, np.clip(expected, -0.5, 0.5), atol=1e-5)
    assert (np.abs(r.actions) > 0.5).any()  # the clip was exercised


def test_categorical_sampling_is_inverse_cdf_of_softmax():
    policy, params = policy_and_params("mlp-16", ActionSpace("discrete", 4))
    packed = PackedPolicy(policy, params)
    steps = 4000
    rng = np.random.default_rng(2)
    noise = rng.random((steps, 1, 1))
    r = Rollout.allocate(policy, noise)
    r.obs[:] = rng.normal(size=(1, 1, OBS))  # the same observation at every step
    for t in range(steps):
        host_act_categorical(t, r.obs, r.times, r.noise, r.actions, packed.flat, packed.layout)
    logits = np.asarray(policy.apply(params, r.obs[0]))[0].astype(np.float64)
    cdf = np.cumsum(np.exp(logits - logits.max()))
    expected = np.minimum((cdf[None] <= noise[:, 0] * cdf[-1]).sum(axis=1), 3)
    np.testing.assert_array_equal(r.actions[:, 0], expected)
    assert r.env_actions is r.actions
    probs = cdf / cdf[-1]
    freqs = np.bincount(r.actions[:, 0], minlength=4) / steps
    np.testing.assert_allclose(freqs, np.diff(probs, prepend=0.0), atol=0.03)


def test_host_step_floors_the_obs_variance_when_asked():
    """obs_min_var > 0: the std is sqrt(max(var, obs_min_var)), as running_stats computes it;
    a feature that is 0 but for rare spikes no longer reaches the clip."""
    min_var, clip_obs, steps, n = 1e-2, 10.0, 200, 2
    policy, params = policy_and_params("scn-16")
    packed = PackedPolicy(policy, params)
    rng = np.random.default_rng(5)
    r = Rollout.allocate(policy, rng.standard_normal((steps, n, ACT)).astype(np.float32))
    obs_stats = HostMeanStd(RunningMeanStd.zeros((OBS,)))
    ret_stats, ret = HostMeanStd(RunningMeanStd(0.0, 1.0, 1e-4)), np.zeros(n)
    settings = host_settings(0.99, clip_obs, 10.0, True, True, min_var)
    ref = RunningMeanStd.zeros((OBS,))
    low, high = np.full(ACT, -np.inf, np.float32), np.full(ACT, np.inf, np.float32)
    plain_peak = 0.0
    for t in range(steps):
        raw = rng.normal(0.0, 1.0, (n, OBS))
        raw[:, 0] = (rng.random(n) < 0.01) * 0.5  # a contact force: mostly 0, rare spikes
        host_step(t, raw, np.zeros(n), np.zeros(n, bool), *r, obs_stats.buf, ret_stats.buf,
                  ret, packed.flat, packed.layout, low, high, settings)
        ref, via_observe = observe(ref, raw, clip_obs, min_var)
        expected = np.clip((raw - ref.mean) / np.sqrt(np.maximum(ref.var, min_var)),
                           -clip_obs, clip_obs)
        np.testing.assert_allclose(via_observe, expected, rtol=1e-12)
        np.testing.assert_allclose(r.obs[t + 1], expected, rtol=1e-6, atol=1e-6)
        plain_peak = max(plain_peak, float(np.abs(ref.normalize(raw, clip_obs)[:, 0]).max()))
    assert plain_peak == clip_obs  # VecNormalize's std sends a spike to the clip ...
    assert np.abs(r.obs[1:, :, 0]).max() <= 0.5 / 0.1 + 1e-6  # ... the floored one to <= 5
    np.testing.assert_allclose(obs_stats.normalize(raw, clip_obs, min_var),
                               ref.normalize(raw, clip_obs, min_var=min_var), rtol=1e-6,
                               atol=1e-6)  # the resume path's normalise


@pytest.mark.parametrize("num_envs", [1, 3])
@pytest.mark.parametrize("normalise", [True, False])
def test_host_step_is_vecnormalize_plus_next_action(num_envs, normalise):
    """Reward scaling, obs normalisation and the next action, against numpy references."""
    gamma, clip_obs, clip_reward, steps = 0.9, 2.0, 1.5, 40
    policy, params = policy_and_params("scn-16")
    packed = PackedPolicy(policy, params)
    rng = np.random.default_rng(3)
    r = Rollout.allocate(policy, rng.standard_normal((steps, num_envs, ACT)).astype(np.float32))
    obs_stats = HostMeanStd(RunningMeanStd.zeros((OBS,)))
    ret_stats = HostMeanStd(RunningMeanStd(0.0, 1.0, 1e-4))
    ret = np.zeros(num_envs)
    settings = host_settings(gamma, clip_obs, clip_reward, normalise, normalise)
    ref_obs, ref_ret = RunningMeanStd.zeros((OBS,)), RunningMeanStd(0.0, 1.0, 1e-4)
    ref_ret_acc = np.zeros(num_envs)
    low, high = np.full(ACT, -np.inf, np.float32), np.full(ACT, np.inf, np.float32)
    for t in range(steps):
        raw = rng.normal(3.0, 2.0, (num_envs, OBS))
        reward = rng.normal(0.0, 5.0, num_envs)
        done = rng.random(num_envs) < 0.1
        host_step(t, raw, reward, done, *r, obs_stats.buf, ret_stats.buf, ret, packed.flat,
                  packed.layout, low, high, settings)
        if normalise:
            ref_ret_acc = ref_ret_acc * gamma + reward
            ref_ret = ref_ret.update(ref_ret_acc)
            scaled = np.clip(reward / np.sqrt(ref_ret.var + 1e-8), -clip_reward, clip_reward)
            ref_ret_acc[done] = 0.0
            ref_obs = ref_obs.update(raw)
            obs_n = ref_obs.normalize(raw, clip_obs)
        else:
            scaled, obs_n = reward, raw
        np.testing.assert_allclose(r.rewards[t], scaled, rtol=1e-6)
        np.testing.assert_array_equal(r.dones[t], done)
        np.testing.assert_allclose(r.obs[t + 1], obs_n, rtol=1e-6, atol=1e-6)
        if t + 1 < steps:
            mean = np.asarray(policy.apply(params, r.obs[t + 1]))
            std = np.exp(np.asarray(params["params"]["log_std"]))
            np.testing.assert_allclose(r.actions[t + 1], mean + std * r.noise[t + 1],
                                       atol=1e-5)
    if normalise:
        np.testing.assert_allclose(ret, ref_ret_acc, rtol=1e-12)
        np.testing.assert_allclose(obs_stats.snapshot().var, ref_obs.var, rtol=1e-9)
        assert (np.abs(r.rewards) == clip_reward).any() and (np.abs(r.obs) == clip_obs).any()


@pytest.mark.parametrize("shape", [(3,), ()])
@pytest.mark.parametrize("batch", [1, 4])
def test_host_in_place_stats_match_the_immutable_ones(shape, batch):
    """HostMeanStd (host loops, in place) gives RunningMeanStd's statistics and normalisation."""
    rng = np.random.default_rng(2)
    start = (RunningMeanStd(0.5, 2.0, 3.0) if shape == () else
             RunningMeanStd(np.full(shape, 0.5), np.full(shape, 2.0), 3.0))
    ref, host = start, HostMeanStd(start)
    for _ in range(200):
        x = rng.normal(1.0, 3.0, (batch, *shape))
        ref = ref.update(x)
        host.update(x)
        np.testing.assert_allclose(host.normalize(x, 1.5), ref.normalize(x, 1.5), rtol=1e-6)
    snap = host.snapshot()
    np.testing.assert_allclose(snap.mean, ref.mean, rtol=1e-9)
    np.testing.assert_allclose(snap.var, ref.var, rtol=1e-9)
    assert snap.count == ref.count == 3.0 + 200 * batch
    assert isinstance(snap.mean, float) == (shape == ())


@pytest.mark.parametrize("reset", [True, False])
@pytest.mark.parametrize("num_envs", [1, 4])
def test_host_observe_is_running_stats_vecnormalize(num_envs, reset):
    """The compiled reward scaling and obs normalisation against their owner, scn.running_stats
    (scale_reward, observe), over a few hundred steps with episode ends; the running return
    restarted at episode ends or not (``reset_return``)."""
    gamma, clip_obs, clip_reward, steps = 0.99, 3.0, 2.0, 300
    policy, _ = policy_and_params("mlp-8")
    rng = np.random.default_rng(7)
    r = Rollout.allocate(policy, np.zeros((steps, num_envs, ACT), np.float32))
    obs_stats = HostMeanStd(RunningMeanStd.zeros((OBS,)))
    ret_stats = HostMeanStd(RunningMeanStd(0.0, 1.0, 1e-4))
    ret = np.zeros(num_envs)
    settings = host_settings(gamma, clip_obs, clip_reward, True, True, reset_return=reset)
    ref_obs, ref_ret_stats = RunningMeanStd.zeros((OBS,)), RunningMeanStd(0.0, 1.0, 1e-4)
    ref_ret = np.zeros(num_envs)
    for t in range(steps):
        raw = rng.normal(np.arange(OBS), 1.0 + np.arange(OBS), (num_envs, OBS))
        reward = rng.normal(1.0, 4.0, num_envs) * (10.0 if t % 97 == 5 else 1.0)
        done = rng.random(num_envs) < 0.03
        host_observe(t, raw, reward, done, r.obs, r.rewards, r.dones, obs_stats.buf,
                     ret_stats.buf, ret, settings)
        ref_ret_stats, ref_ret, scaled = scale_reward(ref_ret_stats, ref_ret, reward, done,
                                                      gamma, clip_reward, reset=reset)
        ref_obs, obs_n = observe(ref_obs, raw, clip_obs)
        if done.any():  # the return of an ended episode restarts at 0, or runs on
            assert (ret[done] == 0).all() == reset
        np.testing.assert_allclose(r.rewards[t], scaled, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(r.obs[t + 1], obs_n, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(ret, ref_ret, rtol=1e-12, atol=1e-12)
    snap = ret_stats.snapshot()
    np.testing.assert_allclose([snap.mean, snap.var, snap.count],
                               [ref_ret_stats.mean, ref_ret_stats.var, ref_ret_stats.count],
                               rtol=1e-9)
    np.testing.assert_allclose(obs_stats.snapshot().var, ref_obs.var, rtol=1e-9)
    assert r.dones.any() and (np.abs(r.rewards) == clip_reward).any()
    assert (np.abs(r.obs[1:]) == clip_obs).any()
