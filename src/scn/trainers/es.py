"""OpenAI-ES (Salimans et al. 2017) building blocks: centered ranks and the mirrored estimate.

The ES trainer (evaluators, runs, checkpoints) is built on these; ES always sees a flat parameter
vector (``scn.policies.ravel``).
"""

from __future__ import annotations

import numpy as np


def centered_ranks(x: np.ndarray) -> np.ndarray:
    """Fitness shaping: the rank of each entry mapped linearly onto ``[-0.5, 0.5]``.

    Ties are ranked by position (stable sort). ``x`` may have any shape; ranks are over all entries.
    """
    flat = np.asarray(x).ravel()
    ranks = np.empty(flat.size, np.float64)
    ranks[np.argsort(flat, kind="stable")] = np.arange(flat.size)
    return (ranks / max(flat.size - 1, 1) - 0.5).reshape(np.shape(x))


def mirrored_gradient(noise: np.ndarray, returns_pos: np.ndarray,
                      returns_neg: np.ndarray) -> np.ndarray:
    """Ascent direction from mirrored pairs ``theta +- sigma * noise[i]``.

    As in Salimans et al.: returns of all ``2 h`` members are centered-ranked jointly, then
    ``g = sum_i (rank+_i - rank-_i) noise_i / (2 h)``. The ``1 / sigma`` factor is left to the
    learning rate, so the L2 coefficient (0.005) has the scale it had there.

    Args:
        noise: ``[h, n_params]`` standard-normal perturbations.
        returns_pos: ``[h]`` returns of ``theta + sigma * noise``.
        returns_neg: ``[h]`` returns of ``theta - sigma * noise``.
    Returns:
        ``[n_params]`` estimate of the gradient of the shaped return.
    """
    shaped = centered_ranks(np.stack([returns_pos, returns_neg], axis=1))  # [h, 2]
    weights = shaped[:, 0] - shaped[:, 1]
    return weights @ noise / shaped.size
