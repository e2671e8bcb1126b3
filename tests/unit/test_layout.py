"""The params layout: Flax tree <-> plain layers, and ES's flat vector."""

import itertools

import jax
import numpy as np
import pytest

from scn.errors import ScnError
from scn.policies import (
    ActionSpace,
    FlatLayout,
    make_policy,
    numpy_forward,
    ravel,
    read_layers,
    to_params,
)

OBS, ACT = 5, 3
SPECS = ["mlp-64", "mlp-8x4x8", "scn-16", "scn-8x8", "linear", "loco-4"]


def perturbed(spec, algo="ppo", seed=0):
    policy = make_policy(spec, algo, (OBS,), ActionSpace.box(ACT))
    params = policy.init(jax.random.key(seed))
    return policy, jax.tree.map(
        lambda p: p + 0.3 * jax.random.normal(jax.random.key(seed + 1), p.shape), params)


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("algo", ["ppo", "es"])
def test_read_and_back_is_the_same_tree(spec, algo):
    policy, params = perturbed(spec, algo)
    rebuilt = to_params(policy, read_layers(policy, params))
    assert jax.tree.structure(rebuilt) == jax.tree.structure(params)
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(rebuilt), strict=True):
        np.testing.assert_array_equal(np.asarray(a), b)


@pytest.mark.parametrize("spec", SPECS)
def test_streams_and_shapes(spec):
    policy, params = perturbed(spec)
    layers = read_layers(policy, params)
    kind = policy.spec.kind
    assert (layers.mlp is not None) == (kind in ("mlp", "scn"))
    assert (layers.linear is not None) == (kind in ("linear", "scn", "loco"))
    assert (layers.cpg is not None) == (kind == "loco")
    assert layers.log_std.shape == (ACT,)
    if layers.mlp is not None:
        assert layers.hidden == policy.spec.hidden
        widths = (OBS, *policy.spec.hidden, ACT)
        assert [a.kernel.shape for a in layers.mlp] == list(itertools.pairwise(widths))
        assert all(a.bias.shape == (a.kernel.shape[1],) for a in layers.mlp[:-1])
        # SCN's MLP stream has no output bias: the linear stream provides it
        assert (layers.mlp[-1].bias is None) == (kind == "scn")
    if layers.linear is not None:
        assert layers.linear.kernel.shape == (OBS, ACT) and layers.linear.bias.shape == (ACT,)
    if layers.cpg is not None:
        assert layers.cpg.amplitude.shape == layers.cpg.phase.shape == (ACT, 4)
    affine = [*(layers.mlp or ()), *([layers.linear] if layers.linear else [])]
    arrays = [x for a in affine for x in (a.kernel, a.bias) if x is not None]
    arrays += [layers.log_std] + ([] if layers.cpg is None else [layers.cpg.frequency])
    assert all(isinstance(x, np.ndarray) and x.dtype == np.float32 for x in arrays)


def test_es_heads_have_no_log_std_and_cnn_specs_have_no_layout():
    policy, params = perturbed("scn-16", "es")
    assert read_layers(policy, params).log_std is None
    cnn = make_policy("cnn-scn-8", "ppo", (4, 84, 84), ActionSpace("discrete", 6))
    with pytest.raises(ScnError, match="CNN"):
        read_layers(cnn, cnn.init(jax.random.key(0)))


@pytest.mark.parametrize("spec", SPECS)
def test_flat_layout_stacks_ravel_vectors(spec):
    policy, params = perturbed(spec, "es")
    flat, unravel = ravel(params)
    layout = FlatLayout(policy)
    assert layout.size == flat.size
    thetas = np.stack([np.asarray(flat) + k for k in range(3)]).astype(np.float32)
    stacked = layout.stacked(thetas)
    for k in range(3):
        member = jax.tree.map(lambda x, k=k: x[k], stacked)
        for a, b in zip(jax.tree.leaves(unravel(thetas[k])), jax.tree.leaves(member),
                        strict=True):
            np.testing.assert_array_equal(np.asarray(a), b)
    # the layers of a stacked tree are views of the vectors, with the member axis first
    layers = read_layers(policy, stacked)
    first = layers.linear.kernel if layers.linear is not None else layers.mlp[0].kernel
    assert first.shape[0] == 3 and np.shares_memory(first, thetas)


def test_stacked_forward_row_is_each_members_own_forward():
    policy, params = perturbed("loco-4", "es")
    flat, unravel = ravel(params)
    thetas = np.stack([np.asarray(flat) * s for s in (1.0, -0.5)]).astype(np.float32)
    obs = np.random.default_rng(0).normal(size=(2, OBS)).astype(np.float32)
    t = np.array([0.3, 1.7], np.float32)
    got = numpy_forward(policy, FlatLayout(policy).stacked(thetas), stacked=True)(obs, t)
    for k in range(2):
        one = numpy_forward(policy, unravel(thetas[k]))(obs[k:k + 1], t[k:k + 1])
        np.testing.assert_allclose(got[k], one[0], rtol=1e-6, atol=1e-7)
