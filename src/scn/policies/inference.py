"""Host-side inference: numpy in, numpy out, no jit dispatch per step.

Dispatching a jitted JAX call costs several times the numpy forward of a small MLP
(docs/benchmarks.md), so CPU-simulator rollouts call the numpy forward built here. CNN specs
(Atari) run a jitted forward instead: their convolutions are too slow in numpy and their envs
come in batches anyway.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np

from scn.errors import ScnError
from scn.policies.layout import CPG, Affine, read_layers
from scn.policies.modules import View
from scn.policies.policy import Params, Policy
from scn.running_stats import RunningMeanStd

Forward = Callable[[np.ndarray, np.ndarray | None, View], np.ndarray]
Stream = Callable[[np.ndarray, np.ndarray | None], np.ndarray]  # (obs, t) -> output


def _stacked_matmul(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``[P, in] x [P, in, out] -> [P, out]``: one member's input times its own weights."""
    return np.matmul(x[:, None, :], w)[:, 0, :]


def _np_mlp(layers: tuple[Affine, ...], act: Callable, mm: Callable) -> Stream:
    hidden = [(a.kernel, a.bias) for a in layers[:-1]]
    w_out, b_out = layers[-1].kernel, layers[-1].bias

    def forward(x: np.ndarray, t=None) -> np.ndarray:
        for w, b in hidden:
            x = act(mm(x, w) + b)
        y = mm(x, w_out)
        return y if b_out is None else y + b_out

    return forward


def _np_linear(layer: Affine, mm: Callable) -> Stream:
    kernel, bias = layer.kernel, layer.bias
    return lambda x, t=None: mm(x, kernel) + bias


def _np_cpg(cpg: CPG) -> Stream:
    amp, freq, phase = cpg.amplitude, cpg.frequency, cpg.phase

    def forward(x: np.ndarray, t) -> np.ndarray:
        t = np.broadcast_to(np.asarray(t, np.float32), x.shape[:-1])[..., None, None]
        return np.sum(amp * np.sin(freq * t + phase), axis=-1)

    return forward


def numpy_forward(policy: Policy, params: Params, stacked: bool = False) -> Forward:
    """The raw output of ``policy.apply`` as a numpy function ``(obs [B, obs], t [B], view)``.

    Matches the JAX forward to float32 rounding (tested). CNN specs get a jitted JAX forward.
    ``stacked=True`` takes params with a leading population axis ``P`` on every leaf and
    observations ``[P, obs]``: row ``p`` is member ``p``'s policy on its own observation (ES
    evaluates a whole population in one call per step). Each row is computed alone, so a member's
    output does not depend on which other members share the call.
    """
    if policy.spec.cnn:
        if stacked:
            raise ScnError("population (stacked) inference is not available for CNN specs")
        jitted = jax.jit(policy.apply, static_argnames="view")
        return lambda obs, t=None, view="full": np.asarray(jitted(params, obs, t, view))
    mm = _stacked_matmul if stacked else np.matmul
    layers = read_layers(policy, params)
    linear = None if layers.linear is None else _np_linear(layers.linear, mm)
    nonlinear = (_np_mlp(layers.mlp, np.tanh, mm) if layers.mlp is not None else
                 _np_cpg(layers.cpg) if layers.cpg is not None else None)
    if linear is None or nonlinear is None:  # one stream (mlp, linear): no views
        only = nonlinear or linear
        return lambda obs, t=None, view="full": only(obs, t)

    def two_streams(obs, t=None, view="full"):  # SCN's MLP or the Locomotor's CPG, plus K s + b
        if view == "linear":
            return linear(obs)
        if view == "nonlinear":
            return nonlinear(obs, t)
        return nonlinear(obs, t) + linear(obs)

    return two_streams


class InferencePolicy:
    """A trained policy as a numpy function: normalise obs, forward, take the deterministic action.

    ``act(obs)`` accepts one observation ``[*obs_shape]`` or a batch ``[B, *obs_shape]`` and
    returns ``[act]`` / ``[B, act]`` (discrete: an integer / ``[B]``). The deterministic action is
    the argmax of the logits, or the Gaussian mean (PPO / ACKTR) or ES output clipped to the
    action space (``raw`` gives the unclipped output). ``view`` runs SCN-L (``linear``) or SCN-N
    (``nonlinear``) on the same params.
    """

    def __init__(self, policy: Policy, params: Params, obs_norm: RunningMeanStd | None = None,
                 obs_clip: float = 10.0, obs_min_var: float | None = None,
                 prev_obs: bool = False):
        self.policy = policy
        self.params = params
        self.obs_norm = obs_norm
        self.obs_clip = obs_clip
        self.obs_min_var = obs_min_var
        """None: VecNormalize's ``sqrt(var + 1e-8)`` (PPO, ACKTR); a number: ES's floored std
        ``sqrt(max(var, obs_min_var))``."""
        self.prev_obs = prev_obs
        """The network reads ``[obs, previous obs]`` (normalised; zeros at an episode's start),
        as ACKTR's continuous variant trains it: ``raw`` then remembers its last observation,
        and ``reset`` forgets it (call it at each episode's start)."""
        self._prev = None
        self._forward = numpy_forward(policy, params)

    def reset(self) -> None:
        """A new episode begins (forgets the previous observation of a ``prev_obs`` policy)."""
        self._prev = None

    def raw(self, obs: np.ndarray, t: np.ndarray | float | None = None,
            view: View = "full") -> np.ndarray:
        """Network output before post-processing (mean / logits / unclipped ES action)."""
        if view != "full":
            self.policy.check_view(view)
        if t is None and self.policy.needs_time:
            raise ScnError("loco policies need t, the time since the episode began")
        obs = np.asarray(obs)
        single = obs.ndim == len(self.policy.obs_shape)
        if single:
            obs = obs[None]
        if self.obs_norm is not None:
            obs = self.obs_norm.normalize(obs, self.obs_clip, min_var=self.obs_min_var or 0.0)
        if not self.policy.spec.cnn:
            obs = obs.astype(np.float32, copy=False)
        if self.prev_obs:
            prev = self._prev if self._prev is not None and self._prev.shape == obs.shape \
                else np.zeros_like(obs)
            self._prev = obs.copy()
            obs = np.concatenate([obs, prev], axis=-1)
        out = self._forward(obs, None if t is None else np.atleast_1d(t), view)
        return out[0] if single else out

    def act(self, obs: np.ndarray, t: np.ndarray | float | None = None,
            view: View = "full") -> np.ndarray:
        return self.policy.postprocess(self.raw(obs, t, view), np)

    __call__ = act

    def sample(self, obs: np.ndarray, rng: np.random.Generator,
               t: np.ndarray | float | None = None, view: View = "full") -> np.ndarray:
        """A draw from the action distribution the policy was trained with, ``[act]`` /
        ``[B, act]`` (discrete: an integer / ``[B]``): Gaussian heads add ``exp(log_std)`` times
        standard normal noise to the mean (unclipped, like PPO's behaviour actions), categorical
        heads sample the softmax of the logits (Gumbel-max). ES policies have no distribution."""
        out = self.raw(obs, t, view)
        if self.policy.head == "gaussian":
            std = np.exp(np.asarray(self.policy.log_std(self.params), np.float64))
            return (out + std * rng.standard_normal(np.shape(out))).astype(np.float32)
        if self.policy.head == "categorical":
            return np.argmax(out - np.log(-np.log(rng.random(np.shape(out)))), axis=-1)
        raise ScnError("ES policies are deterministic: they have no action distribution to "
                       "sample (stochastic evaluation needs a PPO or ACKTR policy)")


class SumPolicy:
    """Several trained policies whose raw outputs add up: the paper's pseudo-SCN.

    Each part keeps its own observation normaliser, as it was trained with it.
    """

    def __init__(self, parts: list[InferencePolicy]):
        first = parts[0].policy
        for p in parts[1:]:
            q = p.policy
            if (q.obs_shape, q.action, q.head) != (first.obs_shape, first.action, first.head):
                raise ScnError("policies to sum must share observation shape, action space and "
                               f"head; got {first.spec.name} and {q.spec.name}")
        self.parts = parts
        self.policy = first

    def reset(self) -> None:
        for p in self.parts:
            p.reset()

    def raw(self, obs: np.ndarray, t=None, view: View = "full") -> np.ndarray:
        if view != "full":
            raise ScnError("a summed policy has no module views")
        return sum(p.raw(obs, t) for p in self.parts)

    def act(self, obs: np.ndarray, t=None, view: View = "full") -> np.ndarray:
        return self.policy.postprocess(self.raw(obs, t, view), np)

    __call__ = act


def pseudo_scn(linear: InferencePolicy, mlp: InferencePolicy) -> SumPolicy:
    """Pseudo-SCN (paper, learned-structure test 3): a trained Linear plus a trained MLP."""
    if linear.policy.spec.kind != "linear" or mlp.policy.spec.kind != "mlp":
        raise ScnError(f"pseudo-SCN sums a linear and an mlp policy, got "
                       f"{linear.policy.spec.name} and {mlp.policy.spec.name}")
    return SumPolicy([linear, mlp])
