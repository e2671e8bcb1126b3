"""ACKTR's pieces: kfac-jax's curvature blocks against the Fisher computed by hand, Baselines'
trust-region clip and step-size rule, the ZFilter, the action map folded into a saved policy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scn.errors import ScnError
from scn.policies import make_policy, numpy_forward
from scn.policies.inference import InferencePolicy
from scn.policies.policy import ActionSpace
from scn.trainers import acktr_kfac as kf
from scn.trainers.acktr import (
    ACKTRConfig,
    ZFilter,
    adapt_step_size,
    fold_action_map,
    gaussian_kl,
)

OBS, ACT = 3, 2


def tiny_policy(seed: int = 0):
    """mlp-4 (two hidden layers of 4) on 3 inputs, 2 Gaussian outputs, params all non-zero."""
    policy = make_policy("mlp-4", "acktr", (OBS,), ActionSpace.box(ACT))
    params = policy.init(jax.random.key(seed))
    noise = jax.random.normal(jax.random.key(seed + 1), (len(jax.tree.leaves(params)),))
    leaves, treedef = jax.tree.flatten(params)
    leaves = [x + 0.3 * noise[i] * jnp.ones_like(x) + 0.2 * jax.random.normal(
        jax.random.key(i), x.shape) for i, x in enumerate(leaves)]
    return policy, jax.tree.unflatten(treedef, leaves)


def batch(n: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {"obs": jnp.asarray(rng.standard_normal((n, OBS)), jnp.float32),
            "actions": jnp.asarray(rng.standard_normal((n, ACT)), jnp.float32)}


def fisher_loss(policy):
    def loss(params, rng, b):
        d = policy.dist(params, b["obs"])
        kf.register_gaussian(d.mean, d.log_std, b["actions"])
        return -jnp.mean(d.log_prob(b["actions"]))

    return loss


def layer_inputs_and_output_grads(policy, params, b):
    """Per example: each dense layer's input ``[n, in]`` and the gradient of the example's own
    ``-log p(a | s)`` with respect to the layer's output ``[n, out]`` (its bias gradient)."""
    p = params["params"]["body"]

    def nll(prm, obs, act):
        return -policy.dist(prm, obs[None]).log_prob(act[None])[0]

    grads = jax.vmap(jax.grad(nll), in_axes=(None, 0, 0))(params, b["obs"], b["actions"])
    g = grads["params"]["body"]
    h0 = b["obs"]
    h1 = jnp.tanh(h0 @ p["hidden_0"]["kernel"] + p["hidden_0"]["bias"])
    h2 = jnp.tanh(h1 @ p["hidden_1"]["kernel"] + p["hidden_1"]["bias"])
    out = [(h0, g["hidden_0"]["bias"]), (h1, g["hidden_1"]["bias"]), (h2, g["out"]["bias"])]
    # the kernel gradient of a dense layer is x g^T: check the bias gradient is g
    np.testing.assert_allclose(g["out"]["kernel"], jnp.einsum("ni,no->nio", h2, g["out"]["bias"]),
                               rtol=1e-5, atol=1e-6)
    return out


def kfac_factors(policy, params, b):
    """kfac-jax's Kronecker factors ``[(A, G), ...]`` of the dense layers after one curvature
    update on ``b`` (its first moving-average estimate is that batch's)."""
    loss = fisher_loss(policy)
    opt = kf.make_optimizer(loss, loss, clip_kl=1e9, momentum=0.0, stats_decay=0.99,
                            inverse_every=1)
    step = kf.KfacStep(opt, params, b, jax.random.key(0), "tiny policy")
    step.step(jax.tree.map(jnp.copy, params), b, jax.random.key(1), 1e-6, 0.0, 0.01)
    blocks = opt._estimator.indices_to_block_map
    states = step.state.estimator_state.blocks_states
    kinds = [type(bl).__name__ for bl in blocks.values()]
    assert kinds == ["DenseTwoKroneckerFactored"] * 3 + ["ScaledIdentity"]  # log-std: generic
    return [tuple(np.asarray(f.value) for f in s.factors) for s in states[:3]]


def homogeneous(x):
    return np.concatenate([np.asarray(x, np.float64), np.ones((len(x), 1))], 1)


def test_one_example_kfac_block_is_the_exact_fisher_block():
    """With one example the Kronecker factorisation is exact: each layer's ``A (x) G`` equals
    the Fisher block ``vec(dl/d[W; b]) vec(dl/d[W; b])^T`` of that example."""
    policy, params = tiny_policy()
    b = batch(1)
    for (a, g), (x, dy) in zip(kfac_factors(policy, params, b),
                               layer_inputs_and_output_grads(policy, params, b), strict=False):
        vec = np.kron(homogeneous(x)[0], np.asarray(dy, np.float64)[0])  # row-major [W; b]
        np.testing.assert_allclose(np.kron(a, g), np.outer(vec, vec), rtol=1e-4, atol=1e-6)


def test_kfac_factors_are_the_batch_means_of_the_exact_fishers_factors():
    """With a batch: ``A = mean x x^T`` (inputs with a 1 for the bias), ``G = mean g g^T``
    (per-example gradients of -log p w.r.t. the layer output, with per-dimension stds), the
    factors of ``mean vec vec^T`` that Baselines' K-FAC keeps."""
    policy, params = tiny_policy(3)
    params["params"]["log_std"] = jnp.asarray([0.5, -0.7])
    b = batch(7, 1)
    for (a, g), (x, dy) in zip(kfac_factors(policy, params, b),
                               layer_inputs_and_output_grads(policy, params, b), strict=False):
        xh, dy = homogeneous(x), np.asarray(dy, np.float64)
        np.testing.assert_allclose(a, xh.T @ xh / len(xh), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(g, dy.T @ dy / len(dy), rtol=1e-4, atol=1e-6)


def exact_kfac_direction(a, g, grad, damping):
    """``(A (x) G + damping I)^-1 vec(grad)`` for ``grad [in+1, out]``, by eigendecomposition
    (Baselines' kfac.py: damping added to the products of the factors' eigenvalues)."""
    ea, qa = np.linalg.eigh(a)
    eg, qg = np.linalg.eigh(g)
    return qa @ ((qa.T @ grad @ qg) / (np.outer(ea, eg) + damping)) @ qg.T


def test_step_is_baselines_preconditioned_and_clipped_update():
    """One step = ``-lr (1 - momentum) scale u``: ``u`` the exact inverse of each layer's
    ``A (x) G + damping`` times its gradient (the log-std: ``g / (1 + damping)``), ``scale =
    min(1, sqrt(clip / (lr^2 u^T g)))``, Baselines' KL clip, here active (scale < 1)."""
    policy, params = tiny_policy(7)
    b = batch(6, 3)
    loss = fisher_loss(policy)
    lr, momentum, damping, clip = 0.3, 0.9, 0.01, 1e-3
    opt = kf.make_optimizer(loss, loss, clip_kl=clip, momentum=momentum, stats_decay=0.99,
                            inverse_every=1)
    step = kf.KfacStep(opt, params, b, jax.random.key(0), "tiny policy")
    new, _ = step.step(jax.tree.map(jnp.copy, params), b, jax.random.key(1),
                       kf.baselines_clip_args(lr, momentum, clip)[0], momentum, damping)
    factors = [tuple(np.asarray(f.value, np.float64) for f in s.factors)
               for s in step.state.estimator_state.blocks_states[:3]]
    grads = jax.tree.map(lambda x: np.asarray(x, np.float64), jax.grad(loss)(params, None, b))
    body = grads["params"]["body"]
    u, g = {}, {}
    for (a, gf), name in zip(factors, ("hidden_0", "hidden_1", "out"), strict=False):
        stacked = np.vstack([body[name]["kernel"], body[name]["bias"][None]])
        u[name], g[name] = exact_kfac_direction(a, gf, stacked, damping), stacked
    u["log_std"] = grads["params"]["log_std"] / (1 + damping)
    g["log_std"] = grads["params"]["log_std"]
    vfv = lr ** 2 * sum(float(np.sum(u[k] * g[k])) for k in u)
    scale = kf.trust_region_scale(lr, clip, vfv / lr ** 2)
    assert 0.01 < scale < 0.9  # the clip is active
    delta = {k: -lr * (1 - momentum) * scale * v for k, v in u.items()}
    moved = jax.tree.map(lambda p, q: np.asarray(p - q, np.float64), new, params)
    for name in ("hidden_0", "hidden_1", "out"):
        got = np.vstack([moved["params"]["body"][name]["kernel"],
                         moved["params"]["body"][name]["bias"][None]])
        np.testing.assert_allclose(got, delta[name], rtol=2e-3, atol=1e-8)
    np.testing.assert_allclose(moved["params"]["log_std"], delta["log_std"], rtol=2e-3)


def test_trust_region_scale():
    assert kf.trust_region_scale(0.5, 0.01, 0.16) == pytest.approx(0.5)  # sqrt(.01 / .04)
    assert kf.trust_region_scale(0.5, 0.04, 0.16) == 1.0
    assert kf.baselines_clip_args(0.25, 0.9, 0.001) == (pytest.approx(0.025),
                                                         pytest.approx(1e-5))


@pytest.mark.parametrize("kl, expected", [
    (0.0041, 0.02),  # above 2 x 0.002: divided by 1.5
    (0.0009, 0.045),  # below 0.002 / 2: multiplied by 1.5
    (0.004, 0.03), (0.001, 0.03), (0.002, 0.03),  # within [target / 2, 2 target]: kept
])
def test_step_size_rule(kl, expected):
    assert adapt_step_size(0.03, kl, ACKTRConfig()) == pytest.approx(expected)


def test_step_size_rule_respects_its_bounds():
    cfg = ACKTRConfig()
    assert adapt_step_size(0.9, 0.0, cfg) == 1.0
    assert adapt_step_size(1.2e-8, 1.0, cfg) == 1e-8


def test_gaussian_kl_matches_the_closed_form():
    m1, s1 = np.array([[0.1, -0.4]]), np.array([[0.8, 1.3]])
    m2, s2 = np.array([[0.3, 0.2]]), np.array([[1.1, 0.9]])
    closed = np.sum(np.log(s2 / s1) + (s1 ** 2 + (m1 - m2) ** 2) / (2 * s2 ** 2) - 0.5)
    assert float(gaussian_kl(m1, s1, m2, s2)[0]) == pytest.approx(closed, rel=1e-6)


def test_zfilter_is_baselines_running_stat():
    rng = np.random.default_rng(0)
    xs = rng.normal(3.0, 2.0, size=(50, 4))
    f = ZFilter((4,), clip=5.0)
    first = f(xs[0])  # one sample: std |x|, so (x - x) / (|x| + 1e-8) = 0
    np.testing.assert_allclose(first, 0.0)
    for i, x in enumerate(xs[1:], start=2):
        y = f(x)
        seen = xs[:i]
        expect = np.clip((x - seen.mean(0)) / (seen.std(0, ddof=1) + 1e-8), -5, 5)
        np.testing.assert_allclose(y, expect, rtol=1e-10)
    rms = f.as_running_mean_std()
    probe = rng.normal(3.0, 2.0, size=(6, 4)) * 3
    np.testing.assert_allclose(rms.normalize(probe, 5.0),
                               np.clip((probe - f.mean) / (f.std + 1e-8), -5, 5), rtol=1e-9)


@pytest.mark.parametrize("spec", ["scn-4", "mlp-4", "linear", "loco-2"])
@pytest.mark.parametrize("prev_obs", [True, False])
def test_rollout_step_is_filter_forward_sample_and_action_map(spec, prev_obs):
    """``acktr_step``, the rollout's compiled host step, against the same step in numpy: the
    ZFilter, the policy input ``[ob, previous ob]`` (zeros first), the policy's mean at the
    episode time, ``mean + std * noise`` and the map from [-1, 1] to the action bounds."""
    from scn.trainers.host_kernels import PackedPolicy, acktr_step

    low, high = np.array([-3.0, 0.0]), np.array([3.0, 2.0])
    width = 2 * OBS if prev_obs else OBS
    policy = make_policy(spec, "acktr", (width,), ActionSpace("box", ACT, tuple(low), tuple(high)))
    params = jax.tree.map(lambda x: x + 0.3, policy.init(jax.random.key(0)))
    std = np.exp(np.asarray(policy.log_std(params), np.float64))
    forward, packed = numpy_forward(policy, params), PackedPolicy(policy, params)
    rng = np.random.default_rng(2)
    raws, noise = rng.normal(1.0, 2.0, (5, OBS)), rng.standard_normal((5, ACT))
    states, times = np.zeros((5, width)), np.arange(5, dtype=np.float32) * 0.05
    means, actions = np.zeros((5, ACT)), np.zeros((5, ACT))
    env_action, kernel_filter, reference = np.zeros(ACT, np.float32), ZFilter((OBS,), 5.0), \
        ZFilter((OBS,), 5.0)
    prev, interior = np.zeros(OBS), 0
    for t in range(5):
        acktr_step(raws[t], kernel_filter.buf, 5.0, t, t == 0, states, times, means, actions,
                   env_action, packed.flat, packed.layout, std, noise, low, high)
        ob = reference(raws[t])
        state = np.concatenate([ob, prev]) if prev_obs else ob
        prev = ob
        mean = forward(state[None].astype(np.float32), times[t:t + 1])[0]
        sample = mean + std * noise[t]
        np.testing.assert_allclose(states[t], state, rtol=1e-12)
        np.testing.assert_allclose(means[t], mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(actions[t], sample, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(env_action, np.clip(low + (sample + 1) * (high - low) / 2,
                                                       low, high), rtol=1e-5, atol=1e-5)
        interior += int(np.sum((env_action > low) & (env_action < high)))
    np.testing.assert_allclose(kernel_filter.buf, reference.buf, rtol=1e-12)
    assert interior > 0  # the map is tested, not only the clip


@pytest.mark.parametrize("spec", ["scn-16", "mlp-8", "linear", "loco-4"])
def test_saved_mean_is_the_trained_action_map(spec):
    """The saved policy's mean is ``low + (mu + 1) (high - low) / 2`` of the trained one."""
    low, high = np.array([-3.0, 0.0]), np.array([3.0, 2.0])
    policy = make_policy(spec, "acktr", (OBS,), ActionSpace("box", 2, tuple(low), tuple(high)))
    params = jax.tree.map(lambda x: x + 0.1, policy.init(jax.random.key(0)))
    obs, t = np.random.default_rng(1).standard_normal((5, OBS)).astype(np.float32), np.ones(5)
    mu = numpy_forward(policy, params)(obs, t)
    folded = numpy_forward(policy, fold_action_map(params, low, high))(obs, t)
    np.testing.assert_allclose(folded, low + (mu + 1) * (high - low) / 2, rtol=1e-5, atol=1e-5)


def test_prev_obs_policy_reads_its_last_observation():
    policy = make_policy("mlp-4", "acktr", (2 * OBS,), ActionSpace.box(ACT))
    params = policy.init(jax.random.key(0))
    inf = InferencePolicy(policy, params, prev_obs=True)
    fwd = numpy_forward(policy, params)
    o1, o2 = np.ones(OBS, np.float32), np.full(OBS, 2.0, np.float32)
    first = inf.raw(o1)
    np.testing.assert_allclose(first, fwd(np.concatenate([o1, 0 * o1])[None])[0], rtol=1e-6)
    np.testing.assert_allclose(inf.raw(o2), fwd(np.concatenate([o2, o1])[None])[0], rtol=1e-6)
    inf.reset()
    np.testing.assert_allclose(inf.raw(o1), first, rtol=1e-6)


def test_unregistered_weight_is_refused():
    """A kernel kfac-jax does not see as a dense layer (an elementwise product) is refused."""
    import flax.linen as nn

    class Odd(nn.Module):
        @nn.compact
        def __call__(self, x):
            w = self.param("kernel", nn.initializers.ones, (x.shape[-1],))
            return jnp.sum(x * w, -1)

    net = Odd()
    params = net.init(jax.random.key(0), jnp.zeros((1, OBS)))
    b = {"x": jnp.ones((4, OBS)), "noise": jnp.zeros(4)}

    def loss(p, rng, bb):
        v = net.apply(p, bb["x"])
        kf.register_value(v, bb["noise"])
        return jnp.mean(v)

    opt = kf.make_optimizer(loss, loss, clip_kl=1.0, momentum=0.9, stats_decay=0.9,
                            inverse_every=1)
    with pytest.raises(ScnError, match="does not recognise the layer"):
        kf.KfacStep(opt, params, b, jax.random.key(0), "odd net")


@pytest.mark.parametrize("kwargs, fragment", [
    ({"variant": "tabular"}, "variant must be auto"),
    ({"desired_kl": 0.0}, "desired_kl must be finite and positive"),
    ({"momentum": 1.0}, "momentum must be in [0, 1)"),
    ({"step_size_factor": 1.0}, "step_size_factor must be greater than 1"),
    ({"step_size": 2.0}, "must lie within [step_size_min, step_size_max]"),
    ({"vf_iters": 0}, "vf_iters must be an integer of at least 1"),
    ({"gae_lambda": 1.5}, "gae_lambda must be finite and in [0, 1]"),
])
def test_config_refuses_nonsense(kwargs, fragment):
    with pytest.raises(ScnError, match=re_escape(fragment)):
        ACKTRConfig(**kwargs)


def re_escape(s: str) -> str:
    import re

    return re.escape(s)
