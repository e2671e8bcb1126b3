"""A policy = parsed spec + the env's spaces + the trainer family; and the value network.

``make_policy("scn-16", "ppo", obs_space, action_space)`` gives a ``Policy`` whose ``init`` makes
Flax params and whose ``apply`` / ``dist`` / ``act`` are pure JAX functions. Trainers never
subclass it; they call these functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

import flax.linen as nn
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

from scn.errors import ScnError
from scn.policies.heads import Categorical, DiagGaussian
from scn.policies.modules import (
    BODY,
    LOG_STD,
    MLP,
    POLICY_GAIN,
    SCN,
    TRUNK,
    VALUE_GAIN,
    VIEWS,
    Linear,
    Locomotor,
    NatureCNN,
    View,
    dense,
)
from scn.policies.specs import Algo, PolicySpec, parse_spec

Head = Literal["gaussian", "categorical", "deterministic"]
Params = Any  # a Flax variables dict: {"params": {...}}


@dataclass(frozen=True)
class ActionSpace:
    """What a policy needs to know of an action space.

    Attributes:
        kind: ``box`` (continuous, 1-D) or ``discrete``.
        dim: action dimension (box) or number of actions (discrete).
        low, high: per-dimension bounds (box; may be infinite), ``()`` for discrete.
    """

    kind: Literal["box", "discrete"]
    dim: int
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()

    @staticmethod
    def box(dim: int, low: float = -1.0, high: float = 1.0) -> ActionSpace:
        return ActionSpace("box", dim, (float(low),) * dim, (float(high),) * dim)

    @staticmethod
    def from_gym(space: gym.Space) -> ActionSpace:
        if isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
            return ActionSpace("box", int(space.shape[0]), tuple(map(float, space.low)),
                               tuple(map(float, space.high)))
        if isinstance(space, gym.spaces.Discrete):
            return ActionSpace("discrete", int(space.n))
        raise ScnError(f"unsupported action space {space}: accepted: a 1-D Box or a Discrete")

    def to_dict(self) -> dict:
        return {"kind": self.kind, "dim": self.dim, "low": list(self.low), "high": list(self.high)}

    @staticmethod
    def from_dict(d: dict) -> ActionSpace:
        return ActionSpace(d["kind"], int(d["dim"]), tuple(d["low"]), tuple(d["high"]))


def obs_shape_of(space: gym.Space) -> tuple[int, ...]:
    """Observation shape of a gymnasium space: a 1-D vector or a 3-D image stack."""
    if isinstance(space, gym.spaces.Box) and len(space.shape) in (1, 3):
        return tuple(int(n) for n in space.shape)
    raise ScnError(f"unsupported observation space {space}: accepted: a 1-D Box (vector) or "
                   "a 3-D Box (image frames)")


class PolicyNet(nn.Module):
    """Spec -> network. Params: ``trunk`` (CNN specs), ``body``, and ``log_std`` (Gaussian).

    ``out_gain`` / ``linear_gain``: init gains of the layer from hidden units to the output (MLP,
    SCN's nonlinear stream; the Locomotor's amplitude std) and of the linear controller ``K``.
    """

    spec: PolicySpec
    out_dim: int
    gaussian: bool
    channels_first: bool = True
    out_gain: float = POLICY_GAIN
    linear_gain: float = POLICY_GAIN

    @nn.compact
    def __call__(self, obs: jax.Array, t: jax.Array | None = None, view: View = "full",
                 features: bool = False):
        """The raw output ``[B, act]``; with ``features`` (CNN specs), ``(out, conv, hidden)``:
        the trunk's flattened features ``[B, 3136]`` and, for an MLP body, its last hidden
        layer ``[B, W]`` (else None), which a shared value head reads."""
        spec, x, gain, k_gain = self.spec, obs, self.out_gain, self.linear_gain
        if spec.cnn:
            x = NatureCNN(self.channels_first, name=TRUNK)(x)
        conv, hidden = x, None
        # Baselines' Atari fc layer is ReLU; MuJoCo policies are tanh.
        act = "relu" if spec.cnn else "tanh"
        if spec.kind == "mlp" and features:
            out, hidden = MLP(spec.hidden, self.out_dim, gain, activation=act, name=BODY)(x, True)
        elif spec.kind == "mlp":
            out = MLP(spec.hidden, self.out_dim, gain, activation=act, name=BODY)(x)
        elif spec.kind == "linear":
            out = Linear(self.out_dim, k_gain, name=BODY)(x)
        elif spec.kind == "scn":
            out = SCN(spec.hidden, self.out_dim, gain, act, k_gain, name=BODY)(x, view)
        else:
            out = Locomotor(spec.components, self.out_dim, gain, linear_gain=k_gain,
                            name=BODY)(x, t, view)
        if self.gaussian:
            self.param(LOG_STD, nn.initializers.zeros, (self.out_dim,))
        return (out, conv, hidden) if features else out


@dataclass(frozen=True)
class Policy:
    """A policy of the paper's family for one env and one trainer family.

    Attributes:
        spec: the parsed spec.
        algo: trainer family; ES gets a deterministic head, PPO/ACKTR a stochastic one.
        obs_shape: ``(obs,)`` for vectors or ``(C, H, W)`` / ``(H, W, C)`` for image stacks.
        action: the action space.
    """

    spec: PolicySpec
    algo: Algo
    obs_shape: tuple[int, ...]
    action: ActionSpace

    @property
    def head(self) -> Head:
        if self.algo == "es":
            return "deterministic"
        return "gaussian" if self.action.kind == "box" else "categorical"

    @property
    def has_views(self) -> bool:
        """SCN and Locomotor have two streams, usable alone (SCN-L / SCN-N)."""
        return self.spec.kind in ("scn", "loco")

    @property
    def needs_time(self) -> bool:
        return self.spec.kind == "loco"

    @cached_property
    def net(self) -> PolicyNet:
        channels_first = len(self.obs_shape) == 3 and self.obs_shape[0] < self.obs_shape[-1]
        return PolicyNet(self.spec, self.action.dim, self.head == "gaussian", channels_first)

    def init(self, key: jax.Array, out_gain: float = POLICY_GAIN,
             linear_gain: float = POLICY_GAIN) -> Params:
        """Fresh params; the gains are ``PolicyNet``'s (they shape the init only, so the params
        are applied by the same ``net`` whatever they were)."""
        obs = jnp.zeros((1, *self.obs_shape), jnp.uint8 if self.spec.cnn else jnp.float32)
        net = self.net.clone(out_gain=out_gain, linear_gain=linear_gain)
        return net.init(key, obs, jnp.zeros((1,)))

    def check_view(self, view: str) -> None:
        if view not in VIEWS:
            raise ScnError(f"unknown module view {view!r}: accepted: {', '.join(VIEWS)}")
        if view != "full" and not self.has_views:
            raise ScnError(f"module view {view!r} needs a two-stream policy (scn or loco), "
                           f"not {self.spec.name}")

    def apply(self, params: Params, obs: jax.Array, t: jax.Array | None = None,
              view: View = "full") -> jax.Array:
        """Raw network output ``[B, act]``: Gaussian mean, logits, or unclipped ES action."""
        self.check_view(view)
        if self.needs_time and t is None:
            raise ScnError("loco policies need t, the time since the episode began")
        return self.net.apply(params, obs, t, view)

    def apply_features(self, params: Params, obs: jax.Array, t: jax.Array | None = None):
        """CNN specs: ``(raw output [B, act], conv features [B, 3136], MLP hidden or None)`` in
        one pass of the trunk, for a value head that shares it (``CnnValueHead``)."""
        if not self.spec.cnn:
            raise ScnError(f"{self.spec.name} has no conv trunk to share")
        return self.net.apply(params, obs, t, "full", True)

    def dist_of(self, params: Params, out: jax.Array) -> DiagGaussian | Categorical:
        """The action distribution of a raw output (``apply``'s or ``apply_features``')."""
        if self.head == "gaussian":
            return DiagGaussian(out, self.log_std(params))
        if self.head == "categorical":
            return Categorical(out)
        raise ScnError("ES policies are deterministic: use Policy.act")

    def log_std(self, params: Params) -> jax.Array:
        return params["params"][LOG_STD]

    def dist(self, params: Params, obs: jax.Array, t: jax.Array | None = None,
             view: View = "full") -> DiagGaussian | Categorical:
        """The action distribution of a stochastic (PPO / ACKTR) policy."""
        return self.dist_of(params, self.apply(params, obs, t, view))

    def act(self, params: Params, obs: jax.Array, t: jax.Array | None = None,
            view: View = "full") -> jax.Array:
        """Deterministic action: argmax of the logits, or the Gaussian mean / ES output clipped to
        the action space's bounds (what training and evaluation send to the env)."""
        return self.postprocess(self.apply(params, obs, t, view), jnp)

    def postprocess(self, out, xp=np):
        """Raw output -> env action, with ``xp`` = numpy or jax.numpy: the argmax of the logits,
        or the output clipped to the box (a Gaussian head's mean too: training clips its env
        actions, and MuJoCo charges control cost on the action it is sent, clipped or not)."""
        if self.action.kind == "discrete":
            return xp.argmax(out, axis=-1)
        return xp.clip(out, np.asarray(self.action.low, np.float32),
                       np.asarray(self.action.high, np.float32))


def make_policy(spec: str | PolicySpec, algo: Algo, obs_space: gym.Space | tuple[int, ...],
                action_space: gym.Space | ActionSpace) -> Policy:
    """Build a policy from a spec string and an env's spaces (gymnasium spaces or plain shapes).

    Raises:
        ScnError: malformed spec, CNN spec on vectors or vector spec on images, unsupported space.
    """
    parsed = parse_spec(spec, algo) if isinstance(spec, str) else spec
    obs_shape = obs_space if isinstance(obs_space, tuple) else obs_shape_of(obs_space)
    action = action_space if isinstance(action_space, ActionSpace) else \
        ActionSpace.from_gym(action_space)
    image = len(obs_shape) == 3
    if len(obs_shape) not in (1, 3) or min(obs_shape) < 1:
        raise ScnError(f"unsupported observation shape {obs_shape}: accepted: (obs,) or "
                       "(C, H, W) / (H, W, C)")
    if parsed.cnn and not image:
        raise ScnError(f"{parsed.name} needs image observations (C, H, W); these have shape "
                       f"{obs_shape}: use a vector spec such as scn-16 or mlp-64")
    if image and not parsed.cnn:
        raise ScnError(f"image observations {obs_shape} need a CNN spec such as cnn-scn-8 or "
                       f"cnn-mlp-512, not {parsed.name}")
    if image and sorted(obs_shape)[1] < 36:  # the smaller spatial side; channels are fewer
        raise ScnError(f"image observations {obs_shape} are too small for the Nature-CNN trunk "
                       "(needs at least 36x36, e.g. 84x84x4)")
    return Policy(parsed, algo, obs_shape, action)


class Critic(nn.Module):
    """Value network, separate from the policy for every policy type.

    Sharing layers with the policy would make the policies' parameter counts, which the paper
    compares, depend on the value function.

    Vectors: 2x64 tanh MLP. Images: Nature-CNN trunk + ReLU fc 512. Output gain 1.0. ``[B]``.
    """

    cnn: bool = False
    channels_first: bool = True

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        if self.cnn:
            x = NatureCNN(self.channels_first, name="trunk")(obs)
            return MLP((512,), 1, VALUE_GAIN, activation="relu", name="head")(x)[..., 0]
        return MLP((64, 64), 1, VALUE_GAIN, name="head")(obs)[..., 0]


class CnnValueHead(nn.Module):
    """The value head on a CNN policy's own trunk (Baselines' ``CnnPolicy`` shares it).

    ``shared_fc``: the policy's MLP body is Baselines' fc 512 (``cnn-mlp-512``), and the value is
    linear on that hidden layer, exactly ``CnnPolicy``. Otherwise (``cnn-scn-8``, ``cnn-mlp-8``):
    Baselines' fc 512 (ReLU) of its own on the shared conv features, then the linear value, so
    every policy's critic has ``CnnPolicy``'s capacity. Output gain 1.0; returns ``[B]``.
    """

    shared_fc: bool = False

    @nn.compact
    def __call__(self, conv: jax.Array, hidden: jax.Array | None) -> jax.Array:
        if self.shared_fc:
            return dense(1, VALUE_GAIN, "head")(hidden)[..., 0]
        return MLP((512,), 1, VALUE_GAIN, activation="relu", name="head")(conv)[..., 0]


BASELINES_FC = 512
"""Width of the fc layer of Baselines' ``nature_cnn``."""


def shares_fc(spec: PolicySpec) -> bool:
    """Whether a CNN spec's body is Baselines' own fc 512 (``cnn-mlp-512``), which its value head
    then reads (see ``CnnValueHead``)."""
    return spec.cnn and spec.kind == "mlp" and spec.hidden == (BASELINES_FC,)


def make_value_head(spec: PolicySpec) -> CnnValueHead:
    """The value head of a CNN policy on its shared trunk (PPO's Atari critic)."""
    if not spec.cnn:
        raise ScnError(f"{spec.name} has no conv trunk: its critic is make_critic's own network")
    return CnnValueHead(shares_fc(spec))


def make_critic(obs_shape: tuple[int, ...]) -> Critic:
    image = len(obs_shape) == 3
    return Critic(cnn=image, channels_first=image and obs_shape[0] < obs_shape[-1])


