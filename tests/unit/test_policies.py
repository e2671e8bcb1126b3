"""Shapes, SCN structure, views, Locomotor, heads and numpy/JAX agreement."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scn.errors import ScnError
from scn.policies import (
    ActionSpace,
    Categorical,
    DiagGaussian,
    InferencePolicy,
    make_critic,
    make_policy,
    pseudo_scn,
)

OBS, ACT, B = 11, 3, 5
VECTOR_SPECS = ["scn-16", "mlp-64", "mlp-16", "linear", "loco-16", "scn-32x32", "scn-8"]


def obs_batch(n=B, dim=OBS, seed=0):
    return np.random.default_rng(seed).standard_normal((n, dim)).astype(np.float32)


def init(spec, algo="ppo", action=None, obs_shape=(OBS,)):
    policy = make_policy(spec, algo, obs_shape, action or ActionSpace.box(ACT))
    return policy, policy.init(jax.random.key(0))


@pytest.mark.parametrize("spec", VECTOR_SPECS)
@pytest.mark.parametrize("algo", ["es", "ppo", "acktr"])
def test_output_shapes_box(spec, algo):
    policy, params = init(spec, algo)
    t = jnp.arange(B, dtype=jnp.float32)
    assert policy.apply(params, obs_batch(), t).shape == (B, ACT)
    assert policy.act(params, obs_batch(), t).shape == (B, ACT)
    if algo == "es":
        assert policy.head == "deterministic"
        assert "log_std" not in params["params"]
    else:
        assert policy.head == "gaussian"
        dist = policy.dist(params, obs_batch(), t)
        assert isinstance(dist, DiagGaussian)
        assert params["params"]["log_std"].shape == (ACT,)
        np.testing.assert_array_equal(params["params"]["log_std"], 0.0)
        a = dist.sample(jax.random.key(1))
        assert a.shape == (B, ACT) and dist.log_prob(a).shape == (B,)
        assert dist.entropy().shape == (B,)


@pytest.mark.parametrize("spec", ["scn-16", "mlp-64", "linear"])
@pytest.mark.parametrize("algo", ["es", "ppo"])
def test_output_shapes_discrete(spec, algo):
    policy, params = init(spec, algo, ActionSpace("discrete", 4))
    assert policy.apply(params, obs_batch()).shape == (B, 4)
    a = policy.act(params, obs_batch())
    assert a.shape == (B,) and a.dtype in (jnp.int32, jnp.int64)
    if algo == "ppo":
        dist = policy.dist(params, obs_batch())
        assert isinstance(dist, Categorical)
        s = dist.sample(jax.random.key(0))
        assert s.shape == (B,) and dist.log_prob(s).shape == (B,)


@pytest.mark.parametrize("spec", ["cnn-scn-8", "cnn-mlp-512", "cnn-mlp-8", "cnn-linear"])
@pytest.mark.parametrize("obs_shape", [(4, 84, 84), (84, 84, 4)])
def test_cnn_shapes(spec, obs_shape):
    policy, params = init(spec, "ppo", ActionSpace("discrete", 6), obs_shape)
    frames = np.random.default_rng(0).integers(0, 255, (2, *obs_shape), dtype=np.uint8)
    assert policy.apply(params, frames).shape == (2, 6)
    assert params["params"]["trunk"]["conv_2"]["kernel"].shape == (3, 3, 64, 64)
    critic = make_critic(obs_shape)
    assert critic.apply(critic.init(jax.random.key(0), frames), frames).shape == (2,)


def test_critic_vector():
    critic = make_critic((OBS,))
    v_params = critic.init(jax.random.key(0), obs_batch())
    assert critic.apply(v_params, obs_batch()).shape == (B,)
    head = v_params["params"]["head"]
    assert head["hidden_0"]["kernel"].shape == (OBS, 64)
    assert head["hidden_1"]["kernel"].shape == (64, 64)


def test_scn_is_nonlinear_plus_linear_exactly():
    policy, params = init("scn-16", "ppo")
    obs = obs_batch()
    full = policy.apply(params, obs)
    lin = policy.apply(params, obs, view="linear")
    non = policy.apply(params, obs, view="nonlinear")
    np.testing.assert_array_equal(full, non + lin)
    body = params["params"]["body"]
    manual = obs @ body["linear"]["kernel"] + body["linear"]["bias"]
    np.testing.assert_allclose(lin, manual, rtol=1e-6, atol=1e-7)


def test_scn_nonlinear_output_layer_has_no_bias():
    for algo in ("es", "ppo"):
        _, params = init("scn-16", algo)
        out = params["params"]["body"]["nonlinear"]["out"]
        assert set(out) == {"kernel"}
        hidden = params["params"]["body"]["nonlinear"]["hidden_0"]
        assert set(hidden) == {"kernel", "bias"}


def test_scn_nonlinear_view_of_zero_input_is_zero():
    # With no output bias and zero hidden biases at init, u_n(0) = 0 exactly.
    policy, params = init("scn-16")
    out = policy.apply(params, np.zeros((1, OBS), np.float32), view="nonlinear")
    np.testing.assert_array_equal(out, 0.0)


def test_baselines_init_gains():
    _, params = init("mlp-64", "ppo", obs_shape=(64,), action=ActionSpace.box(64))
    body = params["params"]["body"]
    w = np.asarray(body["hidden_1"]["kernel"])  # square orthogonal with gain sqrt(2)
    np.testing.assert_allclose(w.T @ w, 2.0 * np.eye(64), atol=1e-4)
    w_out = np.asarray(body["out"]["kernel"])
    np.testing.assert_allclose(w_out.T @ w_out, 1e-4 * np.eye(64), atol=1e-7)
    critic = make_critic((64,))
    v = critic.init(jax.random.key(0), np.zeros((1, 64), np.float32))["params"]["head"]["out"]
    np.testing.assert_allclose(np.linalg.norm(v["kernel"]), 1.0, rtol=1e-5)



def _at(tree, path):
    for key in path:
        tree = tree[key]
    return np.asarray(tree)


# spec -> (path of the output layer on hidden units, path of the linear controller K)
GAIN_PATHS = {
    "scn-16": (("nonlinear", "out", "kernel"), ("linear", "kernel")),
    "mlp-64": (("out", "kernel"), None),
    "linear": (None, ("kernel",)),
    "loco-16": (None, ("linear", "kernel")),
}


@pytest.mark.parametrize("spec", list(GAIN_PATHS))
def test_init_gains_scale_the_output_layer_and_the_linear_controller(spec):
    policy, default = init(spec)
    params = policy.init(jax.random.key(0), out_gain=1.0, linear_gain=0.5)
    body, base = params["params"]["body"], default["params"]["body"]
    out, k = GAIN_PATHS[spec]
    for path, gain in ((out, 1.0), (k, 0.5)):  # orthogonal: every singular value is the gain
        if path is not None:
            sv = np.linalg.svd(_at(body, path), compute_uv=False)
            np.testing.assert_allclose(sv, gain, rtol=1e-5)
    if spec == "loco-16":  # amplitudes ~ N(0, gain^2): the same draw, 100x the default 0.01
        np.testing.assert_allclose(body["amplitude"], 100 * base["amplitude"], rtol=1e-5)
    for path in (("nonlinear", "hidden_0", "kernel"), ("hidden_1", "kernel")):
        if path[0] in body:  # hidden layers are drawn as before
            np.testing.assert_array_equal(_at(body, path), _at(base, path))
    # the same network applies the params whatever the init gains were
    obs, t = obs_batch(), jnp.ones((B,))
    assert policy.apply(params, obs, t).shape == (B, ACT)
    assert not np.allclose(policy.apply(params, obs, t), policy.apply(default, obs, t))


def test_views_only_on_two_stream_policies():
    policy, params = init("mlp-64")
    with pytest.raises(ScnError, match="two-stream"):
        policy.apply(params, obs_batch(), view="linear")
    scn_policy, scn_params = init("scn-16")
    with pytest.raises(ScnError, match="unknown module view"):
        scn_policy.apply(scn_params, obs_batch(), view="middle")


def test_locomotor_depends_on_time_and_has_nonzero_gradients():
    policy, params = init("loco-16", "es")
    obs = obs_batch()
    a0 = policy.apply(params, obs, jnp.zeros(B))
    a1 = policy.apply(params, obs, jnp.full(B, 0.7))
    assert not np.allclose(a0, a1)
    # the linear view ignores time; the nonlinear view ignores the observation
    np.testing.assert_array_equal(policy.apply(params, obs, jnp.zeros(B), view="linear"),
                                  policy.apply(params, obs, jnp.ones(B), view="linear"))
    np.testing.assert_array_equal(policy.apply(params, obs, jnp.ones(B), view="nonlinear"),
                                  policy.apply(params, 2 * obs, jnp.ones(B), view="nonlinear"))
    t = jnp.linspace(0.1, 3.0, B)
    grads = jax.grad(lambda p: jnp.sum(policy.apply(p, obs, t) ** 2))(params)["params"]["body"]
    for name in ("amplitude", "frequency", "phase"):
        assert np.all(np.asarray(grads[name]) != 0.0), name
    for name in ("kernel", "bias"):
        assert np.all(np.asarray(grads["linear"][name]) != 0.0), name
    assert params["params"]["body"]["amplitude"].shape == (ACT, 16)
    with pytest.raises(ScnError, match="need t"):
        policy.apply(params, obs)


def test_locomotor_matches_formula():
    policy, params = init("loco-4", "es")
    body = jax.tree.map(np.asarray, params["params"]["body"])
    obs, t = obs_batch(1), 1.3
    expected = np.sum(body["amplitude"] * np.sin(body["frequency"] * t + body["phase"]), axis=-1)
    expected = expected + obs[0] @ body["linear"]["kernel"] + body["linear"]["bias"]
    np.testing.assert_allclose(policy.apply(params, obs, jnp.array([t]))[0], expected, rtol=1e-5,
                               atol=1e-6)


def test_es_actions_clipped_to_bounds():
    action = ActionSpace("box", 2, (-0.5, 0.0), (0.5, 2.0))
    policy, params = init("linear", "es", action)
    big = 1e4 * obs_batch()
    a = np.asarray(policy.act(params, big))
    assert np.all(a >= [-0.5, 0.0]) and np.all(a <= [0.5, 2.0])
    assert np.any(a == -0.5) or np.any(a == 0.5)
    host = InferencePolicy(policy, params)
    np.testing.assert_allclose(host.act(big), a, rtol=1e-5)


@pytest.mark.parametrize("spec", VECTOR_SPECS)
@pytest.mark.parametrize("algo", ["es", "ppo"])
def test_numpy_and_jax_inference_agree(spec, algo):
    policy, params = init(spec, algo, action=ActionSpace("box", ACT, (-1.0,) * ACT, (1.0,) * ACT))
    # perturb params so the check is not dominated by tiny output gains
    params = jax.tree.map(lambda x: x + 0.3 * jax.random.normal(jax.random.key(3), x.shape), params)
    host = InferencePolicy(policy, params)
    obs, t = obs_batch(), np.linspace(0.0, 5.0, B).astype(np.float32)
    views = ["full", "linear", "nonlinear"] if policy.has_views else ["full"]
    for view in views:
        expected = np.asarray(policy.apply(params, obs, jnp.asarray(t), view=view))
        np.testing.assert_allclose(host.raw(obs, t, view), expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(host.act(obs, t), np.asarray(policy.act(params, obs, t)),
                               rtol=1e-5, atol=1e-5)
    # a single observation gives a single action
    single = host.act(obs[0], t[0])
    assert single.shape == (ACT,)
    np.testing.assert_allclose(single, host.act(obs, t)[0], rtol=1e-5, atol=1e-6)


def test_inference_applies_observation_normaliser():
    from scn.running_stats import RunningMeanStd

    policy, params = init("scn-16")
    data = 3.0 + 2.0 * obs_batch(1000)
    norm = RunningMeanStd.zeros((OBS,)).update(data)
    host = InferencePolicy(policy, params, norm, obs_clip=5.0)
    obs = data[:4]
    expected = policy.apply(params, np.clip((obs - norm.mean) / np.sqrt(norm.var + 1e-8), -5, 5))
    np.testing.assert_allclose(host.raw(obs), np.asarray(expected), rtol=1e-5, atol=1e-6)


def test_cnn_inference_agrees():
    policy, params = init("cnn-scn-8", "ppo", ActionSpace("discrete", 6), (4, 84, 84))
    frames = np.random.default_rng(0).integers(0, 255, (3, 4, 84, 84), dtype=np.uint8)
    host = InferencePolicy(policy, params)
    np.testing.assert_allclose(host.raw(frames), np.asarray(policy.apply(params, frames)),
                               rtol=1e-5, atol=1e-6)
    assert host.act(frames[0]).shape == ()


def test_pseudo_scn_is_the_sum():
    lin_policy, lin_params = init("linear", "ppo")
    mlp_policy, mlp_params = init("mlp-16", "ppo")
    mlp_params = jax.tree.map(lambda x: x + 0.1, mlp_params)
    lin, mlp = InferencePolicy(lin_policy, lin_params), InferencePolicy(mlp_policy, mlp_params)
    pseudo = pseudo_scn(lin, mlp)
    obs = obs_batch()
    np.testing.assert_allclose(pseudo.raw(obs), lin.raw(obs) + mlp.raw(obs), rtol=1e-6)
    with pytest.raises(ScnError, match="pseudo-SCN"):
        pseudo_scn(mlp, lin)
    other, other_params = init("mlp-16", "ppo", ActionSpace.box(ACT + 1))
    with pytest.raises(ScnError, match="must share"):
        pseudo_scn(lin, InferencePolicy(other, other_params))


def test_views_select_streams_on_a_trained_scn_without_copying():
    policy, params = init("scn-16", "ppo")
    params = jax.tree.map(lambda x: x + 0.2, params)
    host = InferencePolicy(policy, params)
    obs = obs_batch()
    np.testing.assert_allclose(host.raw(obs, view="linear") + host.raw(obs, view="nonlinear"),
                               host.raw(obs), rtol=1e-5, atol=1e-6)


def test_deterministic_gaussian_action_is_the_mean_clipped_to_the_box():
    """Training clips every env action, and MuJoCo charges control cost on the action sent."""
    policy, params = init("scn-16", "ppo", ActionSpace.box(ACT, low=-0.4, high=0.4))
    params = jax.tree.map(lambda x: x + 0.2, params)
    host = InferencePolicy(policy, params)
    raw, act = host.raw(obs_batch()), host.act(obs_batch())
    assert np.abs(raw).max() > 0.4
    np.testing.assert_array_equal(act, np.clip(raw, -0.4, 0.4))
    np.testing.assert_allclose(np.asarray(policy.act(params, obs_batch())), act,
                               rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ("obs_shape", "spec", "fragment"),
    [
        ((17,), "cnn-scn-8", "needs image observations"),
        ((4, 84, 84), "scn-16", "need a CNN spec"),
        ((4, 84, 84), "linear", "need a CNN spec"),
        ((4, 16, 16), "cnn-scn-8", "too small"),
        ((3, 3), "scn-16", "unsupported observation shape"),
    ],
)
def test_spec_does_not_fit_observations(obs_shape, spec, fragment):
    with pytest.raises(ScnError, match=fragment):
        make_policy(spec, "ppo", obs_shape, ActionSpace.box(2))


@pytest.mark.parametrize(
    "space",
    [
        gym.spaces.MultiDiscrete([2, 3]),
        gym.spaces.Box(-1, 1, (2, 2)),
        gym.spaces.Dict({"a": gym.spaces.Discrete(2)}),
        gym.spaces.MultiBinary(3),
    ],
)
def test_unsupported_action_space(space):
    with pytest.raises(ScnError, match="unsupported action space"):
        make_policy("scn-16", "ppo", gym.spaces.Box(-1, 1, (4,)), space)


def test_gym_spaces_accepted():
    obs_space = gym.spaces.Box(-np.inf, np.inf, (OBS,))
    policy = make_policy("scn-16", "es", obs_space, gym.spaces.Box(-2.0, 2.0, (ACT,)))
    assert policy.action == ActionSpace.box(ACT, -2.0, 2.0)
    assert policy.obs_shape == (OBS,)
