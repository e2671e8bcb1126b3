"""VALID strided convolutions lowered to GEMMs, for the Nature-CNN trunk on XLA:CPU.

XLA:CPU runs ``lax.conv_general_dilated`` on the Nature CNN's shapes at a fraction of the rate of
its own matrix multiply (docs/benchmarks.md, ``benchmarks/cnn_lowering.py``), so the trunk
computes each convolution as one matmul over patches built from reshapes and slices:

1. space-to-depth: a stride-``s`` convolution with a ``k x k`` kernel (``k`` a multiple of
   ``s``) is a stride-1 convolution with a ``k/s x k/s`` kernel over the input folded into
   ``s x s`` blocks (``[H, W, C] -> [H/s, W/s, s*s*C]``), the kernel folded the same way;
2. patches: a stride-1 ``k' x k'`` convolution is ``k'^2`` shifted slices concatenated along the
   channels (``[Ho, Wo, k'^2 C]``) times the kernel reshaped to ``[k'^2 C, O]``.

The kernel keeps ``lax.conv``'s HWIO layout ``[k, k, C, O]`` (Flax ``nn.Conv``'s), so parameters,
their initialisation and saved policies are those of ``nn.Conv``. ``tests/unit/test_conv.py``
checks every method against ``lax.conv_general_dilated`` (values and gradients).
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp

from scn.errors import ScnError

Method = Literal["patches", "s2d-conv", "xla"]
METHODS: tuple[str, ...] = ("patches", "s2d-conv", "xla")


def out_size(size: int, k: int, s: int) -> int:
    """Output side of a VALID convolution."""
    return (size - k) // s + 1


def space_to_depth(x: jax.Array, s: int) -> jax.Array:
    """``[B, H, W, C] -> [B, H/s, W/s, s*s*C]``, channel order ``(row in block, col, c)``."""
    b, h, w, c = x.shape
    x = x.reshape(b, h // s, s, w // s, s, c).transpose(0, 1, 3, 2, 4, 5)
    return x.reshape(b, h // s, w // s, s * s * c)


def fold_kernel(kernel: jax.Array, s: int) -> jax.Array:
    """``[k, k, C, O] -> [k/s, k/s, s*s*C, O]``, matching ``space_to_depth``'s channel order."""
    k, _, c, o = kernel.shape
    kernel = kernel.reshape(k // s, s, k // s, s, c, o).transpose(0, 2, 1, 3, 4, 5)
    return kernel.reshape(k // s, k // s, s * s * c, o)


def patches_matmul(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """Stride-1 VALID convolution ``[B, H, W, C] * [k, k, C, O] -> [B, Ho, Wo, O]`` as one GEMM."""
    k, _, c, o = kernel.shape
    b, h, w, _ = x.shape
    ho, wo = h - k + 1, w - k + 1
    cols = [x[:, i:i + ho, j:j + wo, :] for i in range(k) for j in range(k)]
    p = jnp.concatenate(cols, axis=-1) if len(cols) > 1 else cols[0]  # [B, Ho, Wo, k*k*C]
    y = p.reshape(b * ho * wo, k * k * c) @ kernel.reshape(k * k * c, o)
    return y.reshape(b, ho, wo, o)


def _xla(x: jax.Array, kernel: jax.Array, s: int) -> jax.Array:
    return jax.lax.conv_general_dilated(x, kernel, (s, s), "VALID",
                                        dimension_numbers=("NHWC", "HWIO", "NHWC"))


def conv2d(x: jax.Array, kernel: jax.Array, stride: int, method: Method = "patches") -> jax.Array:
    """VALID convolution of NHWC ``x [B, H, W, C]`` with HWIO ``kernel [k, k, C, O]``.

    ``patches`` and ``s2d-conv`` need ``k`` to be a multiple of ``stride`` (true of every Nature
    CNN layer); ``s2d-conv`` runs the folded stride-1 convolution with ``lax.conv``.
    """
    k = kernel.shape[0]
    if method == "xla":
        return _xla(x, kernel, stride)
    if method not in METHODS:
        raise ScnError(f"unknown convolution method {method!r}: accepted: {', '.join(METHODS)}")
    if k % stride:
        raise ScnError(f"conv lowering needs the kernel ({k}) to be a multiple of the stride "
                       f"({stride}); use method 'xla'")
    if stride > 1:
        ho, wo = out_size(x.shape[1], k, stride), out_size(x.shape[2], k, stride)
        # the rows and columns a VALID convolution reads: a whole number of s x s blocks
        x = x[:, :(ho - 1) * stride + k, :(wo - 1) * stride + k, :]
        x, kernel = space_to_depth(x, stride), fold_kernel(kernel, stride)
    if method == "s2d-conv":
        return _xla(x, kernel, 1)
    return patches_matmul(x, kernel)
