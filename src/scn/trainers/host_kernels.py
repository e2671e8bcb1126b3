"""Compiled per-step work of host rollouts (numba): policy forward + sampling, running statistics.

Each numpy call has a fixed overhead, and the simulator step between two calls leaves the caches
cold, so the ~35 small numpy calls per env step of a plain numpy host loop cost about as much as
a MuJoCo step (docs/benchmarks.md). Here the host's work between two env steps is one compiled
call, ``host_step``, on a ``Rollout``'s preallocated buffers: scale the step's reward (Baselines
``VecNormalize``: divide by the running std of the discounted return, clip), normalise the new
observation with running statistics updated in place (``host_observe``), and sample the next
action from the policy (``host_act``; ``PackedPolicy``: a vector policy's params in one buffer).
Categorical heads take a second call (``host_act_categorical``). ACKTR's continuous rollout
(one env, whole episodes, Baselines' ``ZFilter``) has its own step, ``acktr_step``.

The pieces compute what ``numpy_forward`` and ``scn.running_stats`` (the owner of the
VecNormalize semantics: ``observe``, ``scale_reward``) compute, tested to float rounding. CNN
specs keep their jitted JAX forward; ``sample`` then draws from its output.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from scn.errors import ScnError
from scn.policies import Policy, read_layers
from scn.policies.policy import Params
from scn.running_stats import EPSILON, RunningMeanStd

# -- policy ------------------------------------------------------------------------------------
# layout header: [n_hidden, has_mlp, has_linear, cpg_components, obs_dim, out_dim], then widths
_HEADER = 6


class PackedPolicy:
    """A vector policy's params in one float32 buffer plus an int64 layout, for ``host_act``.

    ``flat`` holds, in this order and only for the streams the spec has: each hidden layer's
    kernel ``[in, width]`` and bias, the MLP output kernel ``[width, out]`` and bias (zeros for
    SCN's bias-free nonlinear stream), the linear stream's ``K [obs, out]`` and ``b``, the CPG's
    amplitude, frequency and phase ``[out, components]``, and last the Gaussian std ``[out]``.
    The params come from ``scn.policies.read_layers``, the one reader of the params tree.
    """

    def __init__(self, policy: Policy, params: Params):
        if policy.spec.cnn:
            raise ScnError("CNN specs run a jitted JAX forward, not the packed host forward")
        layers = read_layers(policy, params)
        parts = []
        if layers.mlp is not None:
            for layer in layers.mlp[:-1]:
                parts += [layer.kernel, layer.bias]
            out = layers.mlp[-1]
            parts += [out.kernel, np.zeros(out.kernel.shape[1]) if out.bias is None else out.bias]
        if layers.linear is not None:
            parts += [layers.linear.kernel, layers.linear.bias]
        cpg = layers.cpg
        if cpg is not None:
            parts += [cpg.amplitude, cpg.frequency, cpg.phase]
        std = (np.exp(layers.log_std) if policy.head == "gaussian" else
               np.ones(policy.action.dim))
        parts.append(std)
        self.flat = np.concatenate([np.asarray(p, np.float32).ravel() for p in parts])
        hidden = layers.hidden
        self.layout = np.array([len(hidden), layers.mlp is not None, layers.linear is not None,
                                0 if cpg is None else cpg.amplitude.shape[1],
                                policy.obs_shape[0], policy.action.dim, *hidden], np.int64)

    def forward(self, obs: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Raw network output ``[N, act]`` (``host_act`` is the per-step call)."""
        out = np.zeros((obs.shape[0], self.layout[5]), np.float32)
        _forward(obs, times, self.flat, self.layout, out)
        return out


# tanh as XLA:CPU and Eigen compute it in float32: an odd rational minimax approximation on
# [-7.905, 7.905] (numerator degree 13, denominator 6; Eigen's generic_fast_tanh_float), identity
# below 4e-4. Max abs error 4e-7 against libm; vectorises, where libm's tanhf is a scalar call.
_TANH_P = (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05, 5.12229709037114e-08,
           -8.60467152213735e-11, 2.00018790482477e-13, -2.76076847742355e-16)
_TANH_Q = (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04, 1.19825839466702e-06)
_TANH_CLAMP = 7.90531111


@numba.njit(cache=True)
def _tanh(z):
    """In place, for float32 ``z [N, width]``."""
    f = np.float32
    p1, p3, p5, p7, p9, p11, p13 = _TANH_P
    q0, q2, q4, q6 = _TANH_Q
    for n in range(z.shape[0]):
        for j in range(z.shape[1]):
            v = z[n, j]
            x = min(max(v, f(-_TANH_CLAMP)), f(_TANH_CLAMP))
            x2 = x * x
            p = x * (f(p1) + x2 * (f(p3) + x2 * (f(p5) + x2 * (f(p7) + x2 * (
                f(p9) + x2 * (f(p11) + x2 * f(p13)))))))
            q = f(q0) + x2 * (f(q2) + x2 * (f(q4) + x2 * f(q6)))
            z[n, j] = v if abs(v) < f(4e-4) else p / q
    return z


@numba.njit(cache=True)
def _forward(x, t, flat, layout, out):
    n_hidden, has_mlp, has_linear, components, obs_dim, out_dim = layout[:_HEADER]
    o = 0
    out[:] = 0.0
    if has_mlp:
        h, width_in = x, obs_dim
        for i in range(n_hidden):
            width = layout[_HEADER + i]
            w = flat[o:o + width_in * width].reshape((width_in, width))
            o += width_in * width
            h = _tanh(h @ w + flat[o:o + width])
            o += width
            width_in = width
        w = flat[o:o + width_in * out_dim].reshape((width_in, out_dim))
        o += width_in * out_dim
        out += h @ w + flat[o:o + out_dim]
        o += out_dim
    if has_linear:
        w = flat[o:o + obs_dim * out_dim].reshape((obs_dim, out_dim))
        o += obs_dim * out_dim
        out += x @ w + flat[o:o + out_dim]
        o += out_dim
    if components:
        size = out_dim * components
        amp, freq, phase = flat[o:o + size], flat[o + size:o + 2 * size], flat[o + 2 * size:]
        for n in range(x.shape[0]):
            for j in range(out_dim):
                for c in range(j * components, (j + 1) * components):
                    out[n, j] += amp[c] * np.sin(freq[c] * np.float32(t[n]) + phase[c])


@numba.njit(cache=True)
def _sample_categorical(logits, uniform, actions):
    """Inverse-CDF draw from ``softmax(logits)``: the first index whose CDF exceeds ``u``."""
    k = logits.shape[1]
    cdf = np.empty(k)
    for n in range(logits.shape[0]):
        top = logits[n].max()
        total = 0.0
        for j in range(k):
            total += math.exp(logits[n, j] - top)
            cdf[j] = total
        u, choice = uniform[n, 0] * total, k - 1
        for j in range(k):
            if cdf[j] > u:
                choice = j
                break
        actions[n] = choice


def sample(out: np.ndarray, std: np.ndarray | None, noise: np.ndarray, actions: np.ndarray,
           env_actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> None:
    """The heads' sampling for one step's raw output computed elsewhere (CNN specs): Gaussian
    if ``std`` is given, else categorical (``noise`` uniform ``[N, 1]``)."""
    if std is None:
        _sample_categorical(out, noise, actions)
        return
    actions[:] = out + std * noise
    env_actions[:] = np.minimum(np.maximum(actions, low), high)


# -- running statistics ------------------------------------------------------------------------
class HostMeanStd:
    """``RunningMeanStd`` kept in place, for host loops that add a sample every env step.

    In place, because a new immutable ``RunningMeanStd`` per step costs several numpy calls.

    The statistics live in one float64 buffer ``[mean (size), m2 (size), count]`` that the
    compiled calls update: Welford's update for one sample, Chan et al.'s merge for a batch (the
    same statistics as ``RunningMeanStd.update``). Scalar statistics (``shape == ()``) are
    snapshot as Python floats.
    """

    def __init__(self, rms: RunningMeanStd):
        self.shape = np.shape(rms.mean)
        size = int(np.prod(self.shape))
        self.buf = np.concatenate([np.ravel(rms.mean), np.ravel(rms.var) * rms.count,
                                   [rms.count]]).astype(np.float64)
        self._size = size

    @property
    def count(self) -> float:
        return float(self.buf[-1])

    @property
    def mean(self) -> np.ndarray:
        return self.buf[:self._size].reshape(self.shape)

    @property
    def var(self) -> np.ndarray:
        return (self.buf[self._size:2 * self._size] / self.buf[-1]).reshape(self.shape)

    def update(self, x: np.ndarray) -> None:
        """Add a batch ``x: [N, *shape]``."""
        _update(np.ascontiguousarray(x, np.float64).reshape(x.shape[0], self._size), self.buf)

    def normalize(self, x: np.ndarray, clip: float, min_var: float = 0.0) -> np.ndarray:
        """``clip((x - mean) / sqrt(var + eps))`` of ``x [N, *shape]`` as float32 (``min_var >
        0``: ``sqrt(max(var, min_var))`` as the std)."""
        out = np.empty(x.shape, np.float32)
        _normalize(x.reshape(x.shape[0], self._size), self.buf, clip, EPSILON, min_var,
                   out.reshape(x.shape[0], self._size))
        return out

    def snapshot(self) -> RunningMeanStd:
        """The current statistics as an immutable ``RunningMeanStd``."""
        mean, var = self.mean.copy(), self.var
        if self.shape == ():
            return RunningMeanStd(float(mean), float(var), self.count)
        return RunningMeanStd(mean, var, self.count)


@numba.njit(cache=True)
def _update(x, buf):
    n, size = x.shape
    count = buf[2 * size]
    total = count + n
    for i in range(size):
        if n == 1:  # Welford
            delta = x[0, i] - buf[i]
            buf[i] += delta / total
            buf[size + i] += delta * (x[0, i] - buf[i])
        else:  # Chan et al.: merge the batch's mean and m2
            b_mean = 0.0
            for k in range(n):
                b_mean += x[k, i]
            b_mean /= n
            b_m2 = 0.0
            for k in range(n):
                b_m2 += (x[k, i] - b_mean) ** 2
            delta = b_mean - buf[i]
            buf[size + i] += b_m2 + delta * delta * (count * n / total)
            buf[i] += delta * (n / total)
    buf[2 * size] = total


@numba.njit(cache=True)
def _normalize(x, buf, clip, epsilon, min_var, out):
    size = x.shape[1]
    count = buf[2 * size]
    for i in range(size):
        var = buf[size + i] / count
        std = math.sqrt(max(var, min_var)) if min_var > 0.0 else math.sqrt(var + epsilon)
        for k in range(x.shape[0]):
            out[k, i] = min(max((x[k, i] - buf[i]) / std, -clip), clip)


# -- one rollout -------------------------------------------------------------------------------
class Rollout(NamedTuple):
    """The host buffers of one rollout of ``T`` steps of ``N`` envs.

    ``obs[t]`` is the normalised observation the action of step ``t`` was sampled from (row
    ``T``: the one after the last step), ``times[t]`` its episode time (Locomotor Net), ``noise``
    the rollout's sampling noise, ``actions`` the samples, ``env_actions`` what the envs got
    (Gaussian samples clipped to the action bounds; the same array for discrete actions).
    """

    obs: np.ndarray  # [T + 1, N, *obs] float32 (uint8: raw image frames)
    times: np.ndarray  # [T + 1, N] float32
    noise: np.ndarray  # [T, N, act] standard normal, or [T, N, 1] uniform (categorical)
    actions: np.ndarray  # [T, N, act] float32, or [T, N] int32
    env_actions: np.ndarray
    rewards: np.ndarray  # [T, N] float32, scaled
    dones: np.ndarray  # [T, N] float32

    @staticmethod
    def allocate(policy: Policy, noise: np.ndarray, obs_dtype=np.float32) -> Rollout:
        """Zeroed buffers; ``obs_dtype`` uint8 keeps un-normalised image frames as they come."""
        num_steps, n = noise.shape[:2]
        gaussian = policy.head == "gaussian"
        actions = np.zeros((num_steps, n, policy.action.dim) if gaussian else (num_steps, n),
                           np.float32 if gaussian else np.int32)
        return Rollout(np.zeros((num_steps + 1, n, *policy.obs_shape), obs_dtype),
                       np.zeros((num_steps + 1, n), np.float32), noise, actions,
                       np.zeros_like(actions) if gaussian else actions,
                       np.zeros((num_steps, n), np.float32), np.zeros((num_steps, n), np.float32))


# host_observe's settings vector
GAMMA, CLIP_OBS, CLIP_REWARD, NORM_OBS, NORM_REWARD, OBS_MIN_VAR, RESET_RETURN = range(7)


def host_settings(gamma: float, clip_obs: float, clip_reward: float, norm_obs: bool,
                  norm_reward: bool, obs_min_var: float = 0.0,
                  reset_return: bool = True) -> np.ndarray:
    """``host_observe``'s ``settings``: reward discount and clips, which normalisations run, the
    observation std's variance floor (0: VecNormalize's ``sqrt(var + 1e-8)``), whether the
    running discounted return restarts at episode ends."""
    return np.array([gamma, clip_obs, clip_reward, norm_obs, norm_reward, obs_min_var,
                     reset_return], np.float64)


@numba.njit(cache=True)
def host_act(t, obs, times, noise, actions, env_actions, flat, layout, low, high):
    """Gaussian head: row ``t`` of ``actions`` = mean + std * noise for row ``t`` of ``obs``,
    and of ``env_actions`` the same clipped to ``[low, high]``."""
    x, out_dim = obs[t], layout[5]
    out = np.empty((x.shape[0], out_dim), np.float32)
    _forward(x, times[t], flat, layout, out)
    std = flat[flat.shape[0] - out_dim:]
    for n in range(x.shape[0]):
        for j in range(out_dim):
            a = out[n, j] + std[j] * noise[t, n, j]
            actions[t, n, j] = a
            env_actions[t, n, j] = min(max(a, low[j]), high[j])


@numba.njit(cache=True)
def host_act_categorical(t, obs, times, uniform, actions, flat, layout):
    """Categorical head: row ``t`` of ``actions`` drawn from the softmax of the logits."""
    x = obs[t]
    logits = np.empty((x.shape[0], layout[5]), np.float32)
    _forward(x, times[t], flat, layout, logits)
    _sample_categorical(logits, uniform[t], actions[t])


@numba.njit(cache=True)
def host_observe(t, raw_obs, reward, done, obs, rewards, dones, obs_stats, ret_stats, ret,
                 settings):
    """After env step ``t``: its scaled reward and done into row ``t`` of ``rewards`` / ``dones``,
    the new raw observation added to the statistics and normalised into ``obs[t + 1]``.

    ``running_stats.scale_reward`` then ``running_stats.observe``, compiled and in place (the
    tests hold the two to the same numbers)."""
    n = ret.shape[0]
    if settings[NORM_REWARD]:
        for k in range(n):
            ret[k] = ret[k] * settings[GAMMA] + reward[k]
        _update(ret.reshape((n, 1)), ret_stats)
        std = math.sqrt(ret_stats[1] / ret_stats[2] + EPSILON)
        clip = settings[CLIP_REWARD]
    else:
        std, clip = 1.0, np.inf
    for k in range(n):
        rewards[t, k] = min(max(reward[k] / std, -clip), clip)
        dones[t, k] = done[k]
        if done[k] and settings[RESET_RETURN]:
            ret[k] = 0.0
    x, row = raw_obs.reshape((n, -1)), obs[t + 1].reshape((n, -1))
    if settings[NORM_OBS]:
        _update(x, obs_stats)
        _normalize(x, obs_stats, settings[CLIP_OBS], EPSILON, settings[OBS_MIN_VAR], row)
    else:
        row[:] = x


@numba.njit(cache=True)
def host_step(t, raw_obs, reward, done, obs, times, noise, actions, env_actions, rewards, dones,
              obs_stats, ret_stats, ret, flat, layout, low, high, settings):
    """``host_observe``, then (before the last step) ``host_act`` for step ``t + 1``: the whole
    host step of a packed Gaussian policy. ``times[t + 1]`` must be set before (Locomotor)."""
    host_observe(t, raw_obs, reward, done, obs, rewards, dones, obs_stats, ret_stats, ret,
                 settings)
    if t + 1 < actions.shape[0]:
        host_act(t + 1, obs, times, noise, actions, env_actions, flat, layout, low, high)


# -- ACKTR's continuous rollout (Baselines' acktr_cont: one env, whole episodes) -----------------
@numba.njit(cache=True)
def zfilter(raw, buf, clip, out):
    """Baselines' ``ZFilter`` on one observation, in place: add ``raw [d]`` to the running
    statistics ``buf = [mean (d), s (d), n]`` (Welford) and write
    ``clip((raw - mean) / (std + 1e-8))`` into ``out [d]`` (the std of a single sample is
    ``|mean|``, as Baselines' ``RunningStat``)."""
    d = raw.shape[0]
    n = buf[2 * d] + 1.0
    buf[2 * d] = n
    for i in range(d):
        x = np.float64(raw[i])
        if n == 1.0:
            buf[i] = x
        else:
            delta = x - buf[i]
            buf[i] += delta / n
            buf[d + i] += delta * (x - buf[i])
        std = math.sqrt(buf[d + i] / (n - 1.0)) if n > 1.0 else abs(buf[i])
        out[i] = min(max((x - buf[i]) / (std + 1e-8), -clip), clip)


@numba.njit(cache=True)
def acktr_step(raw, buf, clip, row, first, states, times, means, actions, env_action, flat,
               layout, std, noise, low, high):
    """Row ``row`` of an acktr_cont batch from the raw observation ``raw`` of an episode's
    step: ``states[row]`` = [``zfilter(raw)``, the previous step's filtered observation (zeros at
    the episode's ``first`` step)] (just the first half for a policy without the previous
    observation), ``means[row]`` the policy's mean on it (float32 forward, ``times[row]`` for the
    Locomotor), ``actions[row] = mean + std * noise[row]`` and ``env_action`` that sample mapped
    from [-1, 1] to ``[low, high]`` and clipped there."""
    d = raw.shape[0]
    width = states.shape[1]
    zfilter(raw, buf, clip, states[row, :d])
    if width > d:
        for i in range(d):
            states[row, d + i] = 0.0 if first else states[row - 1, i]
    x = np.empty((1, width), np.float32)
    for i in range(width):
        x[0, i] = states[row, i]
    out = np.empty((1, layout[5]), np.float32)
    _forward(x, times[row:row + 1], flat, layout, out)
    for j in range(out.shape[1]):
        mean = np.float64(out[0, j])
        a = mean + std[j] * noise[row, j]
        means[row, j] = mean
        actions[row, j] = a
        env_action[j] = min(max(low[j] + (a + 1.0) * 0.5 * (high[j] - low[j]), low[j]), high[j])
