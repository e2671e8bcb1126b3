"""The GEMM lowering of the Nature CNN's convolutions equals lax.conv (values and gradients)."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scn.errors import ScnError
from scn.policies.conv import conv2d, fold_kernel, space_to_depth
from scn.policies.modules import HIDDEN_GAIN, NATURE_LAYERS, NatureCNN


def _xla(x, w, s):
    return jax.lax.conv_general_dilated(x, w, (s, s), "VALID",
                                        dimension_numbers=("NHWC", "HWIO", "NHWC"))


# the Nature CNN's three layers (fewer channels), and odd sizes whose last rows VALID drops
CASES = [(84, 4, 8, 8, 4), (20, 8, 16, 4, 2), (9, 16, 8, 3, 1), (23, 2, 3, 4, 2)]


# the first case and the space-to-depth method in the default run, the rest in CI's second pass
@pytest.mark.parametrize(("method", "size", "cin", "feat", "k", "s"),
                         [("patches", *CASES[0]), ("s2d-conv", *CASES[0])]
                         + [pytest.param("patches", *c, marks=pytest.mark.slow) for c in CASES[1:]])
def test_lowered_conv_matches_lax_conv(method, size, cin, feat, k, s):
    kx, kw, kg = jax.random.split(jax.random.key(0), 3)
    x = jax.random.normal(kx, (2, size, size + 1, cin))
    w = jax.random.normal(kw, (k, k, cin, feat)) / np.sqrt(k * k * cin)
    ref, ours = _xla(x, w, s), conv2d(x, w, s, method)
    assert ours.shape == ref.shape
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-4)
    # gradients w.r.t. input and kernel of a random projection of the output
    g = jax.random.normal(kg, ref.shape)
    grads = [jax.grad(lambda x, w, f=f: jnp.sum(f(x, w) * g), argnums=(0, 1))(x, w)
             for f in (lambda x, w: _xla(x, w, s), lambda x, w: conv2d(x, w, s, method))]
    for a, b in zip(*grads, strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-3)


def test_space_to_depth_and_kernel_fold_agree():
    """A 4x4/2 conv at one output pixel is the folded 2x2 kernel over the folded input."""
    x = np.arange(1 * 4 * 4 * 2, dtype=np.float32).reshape(1, 4, 4, 2)
    w = np.arange(4 * 4 * 2 * 1, dtype=np.float32).reshape(4, 4, 2, 1)
    direct = float(np.sum(x[0] * w[..., 0]))
    x2, w2 = np.asarray(space_to_depth(x, 2)), np.asarray(fold_kernel(w, 2))
    folded = float(np.sum(x2[0] * w2[..., 0]))
    assert direct == folded


def test_kernel_not_a_multiple_of_stride_is_refused():
    with pytest.raises(ScnError, match="multiple of the stride"):
        conv2d(jnp.zeros((1, 10, 10, 1)), jnp.zeros((3, 3, 1, 1)), 2)


class _ReferenceTrunk(nn.Module):
    """Baselines' nature_cnn convs with Flax nn.Conv (lax.conv)."""

    @nn.compact
    def __call__(self, x):
        x = jnp.asarray(x, jnp.float32) / 255.0
        for i, (feat, k, s) in enumerate(NATURE_LAYERS):
            x = nn.relu(nn.Conv(feat, (k, k), (s, s), padding="VALID", name=f"conv_{i}",
                                kernel_init=nn.initializers.orthogonal(HIDDEN_GAIN))(x))
        return x.reshape((x.shape[0], -1))


def test_nature_cnn_has_nn_conv_params_and_outputs():
    obs = jax.random.randint(jax.random.key(1), (2, 84, 84, 4), 0, 256).astype(jnp.uint8)
    ref = _ReferenceTrunk()
    ours = NatureCNN(channels_first=False)
    p_ref, p_ours = ref.init(jax.random.key(2), obs), ours.init(jax.random.key(2), obs)
    # same tree, same initial values: saved policies and seeds mean the same as before
    jax.tree.map(np.testing.assert_array_equal, p_ref, p_ours)
    out = ours.apply(p_ours, obs)
    assert out.shape == (2, 3136)
    np.testing.assert_allclose(out, ref.apply(p_ref, obs), rtol=1e-4, atol=1e-5)
