"""PPO (Schulman et al. 2017) with OpenAI Baselines ppo2's MuJoCo defaults.

Reads top to bottom: config, loss, the jitted update (GAE, then ``lax.scan`` over epochs and
minibatches: one XLA call per iteration), host collection (one compiled call per env step,
``scn.trainers.host_kernels``), and the learner that ``scn.trainers.base.train`` drives (logs,
checkpoints and resume are the shared lifecycle's).

Every vector policy spec gets the same separate 2x64 tanh critic, so comparisons vary the policy
alone. CNN specs (Atari) share the policy's Nature-CNN trunk with the value head, as Baselines'
``CnnPolicy`` does (``scn.policies.CnnValueHead``): one trunk pass gives both, and both losses
train it. Observations and rewards are normalised as Baselines' ``VecNormalize`` does (off on
Atari); both running statistics are part of the checkpointed trainer state.
"""

from __future__ import annotations

import json
from dataclasses import astuple, dataclass, replace
from pathlib import Path
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization

from scn.envs.vector import HostEnvs, make_host_envs
from scn.errors import ScnError
from scn.policies import (
    POLICY_GAIN,
    Policy,
    critic_input_mask,
    linear_input_mask,
    make_critic,
    make_policy,
    make_value_head,
    numpy_forward,
    save_policy,
)
from scn.running_stats import RunningMeanStd
from scn.trainers.base import Iteration, RunSpec, Trainer, check_fields
from scn.trainers.common import explained_variance, gae, linear_schedule, restore_layout
from scn.trainers.host_kernels import (
    HostMeanStd,
    PackedPolicy,
    Rollout,
    host_act,
    host_act_categorical,
    host_observe,
    host_settings,
    host_step,
    sample,
)
from scn.trainers.rollout import Batch, Collector


class ProtocolParts(NamedTuple):
    """The three parts in which Baselines ppo2 changed between the paper and 2019."""

    anneal_lr: bool
    clip_actions: bool
    reset_return: bool


Protocol = Literal["baselines-2019", "baselines-2018"]
# The parts each protocol gives anneal_lr, clip_actions and reset_return (openai/baselines):
# baselines-2018 is ppo2 as the paper (ICML 2018) could run it, from d9b3660 (2018-02-05) to
# 24fe3d6 (2018-05-21): run_mujoco.py passes lr=3e-4 as a float, which learn() keeps constant;
# the Runner sends the raw Gaussian sample to env.step; VecNormalize's running return is never
# reset. baselines-2019 is ppo2 as it became: the lr annealed from 8c2aea2 (2018-08-13), the
# running return reset at episode ends from ad219e2 (2018-09-06), Box actions clipped by
# ClipActionsWrapper from 9b68103 (2019-05-08); CleanRL and Stable-Baselines3 do all three.
PROTOCOLS: dict[str, ProtocolParts] = {
    "baselines-2018": ProtocolParts(anneal_lr=False, clip_actions=False, reset_return=False),
    "baselines-2019": ProtocolParts(anneal_lr=True, clip_actions=True, reset_return=True),
}


@dataclass(frozen=True, eq=False)
class PPOConfig:
    """PPO hyperparameters; defaults are Baselines ppo2's MuJoCo settings. Two configs are
    equal when they train alike: a part left to the protocol equals the same part set."""

    protocol: Protocol = "baselines-2019"
    """Which Baselines ppo2 to follow where it changed after the paper: the default of
    anneal_lr, clip_actions and reset_return. baselines-2018: as the paper could run it
    (constant learning rate, raw actions to the env, the running return never reset; the
    paper's experiment sets use it); baselines-2019: as ppo2, CleanRL and Stable-Baselines3
    run it later (annealed, clipped, reset). docs/usage.md names the Baselines commits."""
    num_envs: int = 1
    """Parallel envs (Baselines MuJoCo: 1)."""
    num_steps: int = 2048
    """Steps per env per iteration."""
    num_minibatches: int = 32
    """Minibatches per epoch."""
    update_epochs: int = 10
    """Epochs over each batch."""
    learning_rate: float = 3e-4
    """Adam step size at the start."""
    anneal_lr: bool | None = None
    """Anneal the step size linearly to 0 over the run (True) or keep it constant (False).
    None: the protocol's (baselines-2019 anneals, baselines-2018 does not)."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_coef: float = 0.2
    """Surrogate clipping range (also the value clipping range, as in ppo2)."""
    anneal_clip: bool = False
    """Anneal the clipping range linearly to 0 over the run, as the step size (Baselines' Atari
    ``cliprange=lambda f: f * 0.1``); constant per iteration."""
    clip_vloss: bool = True
    """Clip the value loss around the old value predictions."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    adam_eps: float = 1e-5
    """Adam epsilon."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    norm_obs: bool = True
    """Normalise observations with running statistics."""
    norm_reward: bool = True
    """Scale rewards by the running std of the discounted return."""
    clip_actions: bool | None = None
    """Clip each Gaussian sample to the action bounds before ``env.step`` (True), or send the
    raw sample (False): the env then charges its costs on it and clamps it itself (MuJoCo's
    ctrlrange, the PyBullet robots, the driving simulator). The stored action, its log-prob and
    what the policy learns from are the raw sample either way. None: the protocol's
    (baselines-2019 clips, baselines-2018 sends the raw sample)."""
    reset_return: bool | None = None
    """Restart reward scaling's running discounted return at 0 where an episode ends (True), or
    let it run on into the next episode (False). None: the protocol's (baselines-2019 resets,
    baselines-2018 does not)."""
    clip_obs: float = 10.0
    """Clip normalised observations to +-clip_obs."""
    obs_min_var: float = 0.0
    """Floor of the variance in the observation std, ``sqrt(max(var, obs_min_var))`` (ES's
    normaliser; es-starter's 1e-2); 0: VecNormalize's ``sqrt(var + 1e-8)``, Baselines'. A floor
    keeps entries that are near zero but for rare spikes (Ant-v5's contact forces) from
    entering the network at up to ``clip_obs`` standard deviations."""
    clip_reward: float = 10.0
    """Clip scaled rewards to +-clip_reward."""
    bootstrap_truncation: bool = False
    """Bootstrap the value where an episode is cut by a time limit: its last reward gets
    ``gamma * V(final observation)``, as Stable-Baselines3 does. Off by default: Baselines,
    CleanRL's ``ppo_continuous_action.py`` and the paper's runs treat truncation as
    termination. Host backends only (the JAX-native envs do not expose the final observation of
    a reset episode)."""
    init_out_gain: float = POLICY_GAIN
    """Orthogonal-init gain of the policy layer from hidden units to the action mean (MLP
    output, SCN's nonlinear stream; the Locomotor's amplitude std): ppo2's 0.01."""
    init_linear_gain: float = POLICY_GAIN
    """Orthogonal-init gain of the linear controller ``K`` (SCN's linear stream, the Linear
    policy); the paper does not give it: 0.01, as the policy output."""
    linear_inputs: int = 0
    """Let the linear controller ``K`` (SCN's and the Locomotor's linear stream, the Linear
    policy) read only the first ``linear_inputs`` observation entries: its other rows start at 0
    and get no gradient, so they stay 0; the nonlinear stream and the critic read every entry.
    0: every entry (the paper's SCN). A probe of which inputs a linear stream should see (Ant-v5's
    contact forces are its entries from 27 on)."""
    critic_inputs: int = 0
    """Let the critic (the vector value network) read only the first ``critic_inputs``
    observation entries: its first layer's rows for the others start at 0 and get no gradient.
    0: every entry (Baselines'). A probe, with ``linear_inputs``, of which part of a PPO agent
    an input harms."""

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def parts(self) -> ProtocolParts:
        """anneal_lr, clip_actions and reset_return as the run uses them: each as set, or the
        protocol's where it is None. Read these, never the fields."""
        given = (self.anneal_lr, self.clip_actions, self.reset_return)
        return ProtocolParts(*(p if g is None else g
                               for g, p in zip(given, PROTOCOLS[self.protocol], strict=True)))

    def resolved(self) -> PPOConfig:
        """This config with the protocol's parts written out: what ``config.json`` records."""
        return replace(self, **self.parts._asdict())

    def __eq__(self, other: object) -> bool:
        if type(other) is not PPOConfig:
            return NotImplemented
        return astuple(self.resolved()) == astuple(other.resolved())

    def __hash__(self) -> int:
        return hash(astuple(self.resolved()))

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise ScnError(f"PPOConfig.protocol must be one of {', '.join(PROTOCOLS)}, got "
                           f"{self.protocol!r}")
        for name in ProtocolParts._fields:
            value = getattr(self, name)
            if not (value is None or isinstance(value, bool)):
                raise ScnError(f"PPOConfig.{name} must be true, false or None (the protocol's), "
                               f"got {value!r}")
        check_fields(self, at_least_one=("num_envs", "num_steps", "num_minibatches",
                                         "update_epochs"),
                     positive=("learning_rate", "clip_coef", "max_grad_norm", "adam_eps",
                               "clip_obs", "clip_reward"),
                     non_negative=("ent_coef", "vf_coef", "init_out_gain", "init_linear_gain",
                                   "obs_min_var"),
                     unit=("gamma", "gae_lambda"))
        for name in ("linear_inputs", "critic_inputs"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ScnError(f"PPOConfig.{name} must be an integer of at least 0 (0: every "
                               f"observation entry), got {n!r}")
        if self.batch_size % self.num_minibatches:
            raise ScnError(f"PPOConfig.num_minibatches ({self.num_minibatches}) must divide "
                           f"num_envs x num_steps ({self.batch_size})")


# Baselines ppo2's Atari settings (ppo2/run_atari.py of early 2018: 8 envs x 128 steps, 4
# minibatches x 4 epochs, lr 2.5e-4 and clip range 0.1 both annealed to 0 (run_atari.py passes
# both as functions, so under either protocol), entropy 0.01); no VecNormalize on Atari.
# Every PPO run on an Atari game starts from these (``TRAINER.family_defaults``, read by
# ``scn.trainers.base.base_config``), whichever command or experiment set plans it.
ATARI_PPO = PPOConfig(num_envs=8, num_steps=128, num_minibatches=4, update_epochs=4,
                      learning_rate=2.5e-4, anneal_lr=True, clip_coef=0.1, anneal_clip=True,
                      ent_coef=0.01, norm_obs=False, norm_reward=False)


class PPOState(NamedTuple):
    params: dict  # {"policy": ..., "critic": ...}
    opt_state: Any


# -- loss and update (pure, jitted) ------------------------------------------------------------
def shared_forward(params: dict, obs: jax.Array, times: jax.Array, policy: Policy, critic):
    """CNN specs: ``(action distribution, value)`` from one pass of the shared trunk."""
    out, conv, hidden = policy.apply_features(params["policy"], obs, times)
    return policy.dist_of(params["policy"], out), critic.apply(params["critic"], conv, hidden)


def value_of(params: dict, obs: jax.Array, policy: Policy, critic) -> jax.Array:
    """The critic's value of ``obs`` (on the shared trunk for CNN specs)."""
    if policy.spec.cnn:
        return shared_forward(params, obs, jnp.zeros(obs.shape[:-3]), policy, critic)[1]
    return critic.apply(params["critic"], obs)


def ppo_loss(params: dict, mb: dict, policy: Policy, critic, cfg: PPOConfig,
             clip_coef: jax.Array | float | None = None):
    """Clipped surrogate + clipped value loss - entropy bonus, Baselines ppo2 (paper eq. 7).

    ``clip_coef``: this iteration's clipping range (``anneal_clip``); None: ``cfg.clip_coef``.
    """
    clip = cfg.clip_coef if clip_coef is None else clip_coef
    if policy.spec.cnn:
        dist, value = shared_forward(params, mb["obs"], mb["times"], policy, critic)
    else:
        dist = policy.dist(params["policy"], mb["obs"], mb["times"])
    logp = dist.log_prob(mb["actions"])
    log_ratio = logp - mb["logp"]
    ratio = jnp.exp(log_ratio)
    adv = mb["advantages"]
    if cfg.norm_adv:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg_loss = jnp.maximum(-adv * ratio, -adv * jnp.clip(ratio, 1 - clip, 1 + clip)).mean()
    if not policy.spec.cnn:
        value = critic.apply(params["critic"], mb["obs"])
    v_loss = (value - mb["returns"]) ** 2
    if cfg.clip_vloss:
        clipped = mb["values"] + jnp.clip(value - mb["values"], -clip, clip)
        v_loss = jnp.maximum(v_loss, (clipped - mb["returns"]) ** 2)
    v_loss = 0.5 * v_loss.mean()
    entropy = dist.entropy().mean()
    loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
    metrics = {
        "losses/policy_loss": pg_loss,
        "losses/value_loss": v_loss,
        "losses/entropy": entropy,
        "losses/approx_kl": ((ratio - 1) - log_ratio).mean(),
        "losses/clipfrac": (jnp.abs(ratio - 1) > clip).mean(),
        "losses/loss": loss,
    }
    return loss, metrics


def make_optimizer(cfg: PPOConfig, num_updates: int) -> optax.GradientTransformation:
    """Grad-norm clip + Adam (step size annealed or constant: ``cfg.parts.anneal_lr``), on the
    raveled parameter vector:
    ``optax.flatten`` turns ~13 small leaves into one, which makes the update faster at ppo2's sizes
    (``benchmarks/ppo_update_layout.py``)."""
    return optax.flatten(optax.chain(
        optax.clip_by_global_norm(cfg.max_grad_norm),
        optax.adam(linear_schedule(cfg.learning_rate, cfg.update_epochs * cfg.num_minibatches,
                                   num_updates, cfg.parts.anneal_lr), eps=cfg.adam_eps),
    ))


def epoch_permutations(cfg: PPOConfig, seed: int, iteration: int) -> np.ndarray:
    """``[update_epochs, batch_size]`` int32: the sample order of each epoch of one iteration.

    Drawn on the host, from ``(seed, iteration)`` alone, so a resumed run draws the same ones:
    XLA:CPU sorts slowly: ``jax.random.permutation`` costs many times numpy's permutation
    (``benchmarks/train_loop_overheads.py``, docs/benchmarks.md).
    """
    rng = np.random.default_rng([seed, iteration])
    return np.stack([rng.permutation(cfg.batch_size).astype(np.int32)
                     for _ in range(cfg.update_epochs)])


def make_update(policy: Policy, critic, cfg: PPOConfig, optimizer: optax.GradientTransformation,
                grad_mask: dict | None = None):
    """The whole PPO update of one iteration as one jitted function
    ``(state, batch, permutations[, clip_coef]) -> (state, metrics)``, ``permutations`` from
    ``epoch_permutations``, ``clip_coef`` this iteration's clipping range (``anneal_clip``).
    ``grad_mask`` (``input_masks``) multiplies the gradients: where it is 0 a parameter gets no
    gradient, and Adam, whose moments stay 0 there, leaves it where it is."""
    mb_size = cfg.batch_size // cfg.num_minibatches
    grad_fn = jax.grad(ppo_loss, has_aux=True)

    def minibatch_step(carry, mb, clip):
        params, opt_state = carry
        grads, metrics = grad_fn(params, mb, policy, critic, cfg, clip)
        if grad_mask is not None:
            grads = jax.tree.map(jnp.multiply, grads, grad_mask)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), metrics

    def epoch(carry, perm, data, clip):
        mbs = jax.tree.map(lambda x: x[perm].reshape(cfg.num_minibatches, mb_size, *x.shape[1:]),
                           data)
        return jax.lax.scan(lambda c, mb: minibatch_step(c, mb, clip), carry, mbs)

    @jax.jit
    def update(state: PPOState, batch: Batch, permutations: jax.Array,
               clip_coef: jax.Array | None = None):
        pi_params, v_params = state.params["policy"], state.params["critic"]
        if policy.spec.cnn:  # one trunk pass for the log-probs and the values
            dist, values = shared_forward(state.params, batch.obs, batch.times, policy, critic)
            logp = dist.log_prob(batch.actions)
        else:
            values = critic.apply(v_params, batch.obs)
        last_value = value_of(state.params, batch.last_obs, policy, critic)
        if not policy.spec.cnn:
            logp = policy.dist(pi_params, batch.obs, batch.times).log_prob(batch.actions)
        rewards = batch.rewards
        if batch.final_obs is not None:  # bootstrap_truncation: r_t += gamma V(s_final)
            rewards = rewards + cfg.gamma * batch.truncated * value_of(
                state.params, batch.final_obs, policy, critic)
        advantages, returns = gae(rewards, values, batch.dones, last_value, cfg.gamma,
                                  cfg.gae_lambda)
        flat = lambda x: x.reshape(cfg.batch_size, *x.shape[2:])  # noqa: E731
        data = {"obs": flat(batch.obs), "times": flat(batch.times),
                "actions": flat(batch.actions), "logp": flat(logp), "values": flat(values),
                "advantages": flat(advantages), "returns": flat(returns)}
        (params, opt_state), metrics = jax.lax.scan(
            lambda c, perm: epoch(c, perm, data, clip_coef), (state.params, state.opt_state),
            permutations)
        metrics = jax.tree.map(jnp.mean, metrics)
        metrics["losses/explained_variance"] = explained_variance(values, returns)
        return PPOState(params, opt_state), metrics

    return update


# -- host collection ---------------------------------------------------------------------------
class HostAgent:
    """Per-step work on the host: normalise obs, policy forward + sampling, scale reward.

    Each is one compiled call on preallocated arrays (``scn.trainers.host_kernels``); this loop
    is what the simulator's step rate is compared against (docs/benchmarks.md).
    """

    def __init__(self, policy: Policy, cfg: PPOConfig, num_envs: int, seed: int):
        self.policy, self.cfg = policy, cfg
        self._obs_stats = HostMeanStd(RunningMeanStd.zeros(policy.obs_shape))
        self._ret_stats = HostMeanStd(RunningMeanStd(0.0, 1.0, 1e-4))
        self.ret = np.zeros(num_envs)  # running discounted return, for reward scaling
        self.rng = np.random.default_rng(seed)
        box = policy.action.kind == "box"
        self.low = np.asarray(policy.action.low if box else (), np.float32)
        self.high = np.asarray(policy.action.high if box else (), np.float32)
        if not cfg.parts.clip_actions:  # the raw sample goes to the env (baselines-2018)
            self.low, self.high = np.full_like(self.low, -np.inf), np.full_like(self.high, np.inf)
        self._gaussian = policy.head == "gaussian"
        self._fused = self._gaussian and not policy.spec.cnn  # one host_step call per step
        # frames stay uint8 (a quarter of float32's bytes) where they are not normalised
        self.obs_dtype = np.uint8 if policy.spec.cnn and not cfg.norm_obs else np.float32
        self._settings = host_settings(cfg.gamma, cfg.clip_obs, cfg.clip_reward, cfg.norm_obs,
                                       cfg.norm_reward, cfg.obs_min_var, cfg.parts.reset_return)

    @property
    def obs_rms(self) -> RunningMeanStd:
        return self._obs_stats.snapshot()

    @property
    def ret_rms(self) -> RunningMeanStd:
        return self._ret_stats.snapshot()

    def set_params(self, policy_params) -> None:
        if self.policy.spec.cnn:  # a jitted JAX forward, then the sampling
            self._packed, self._pi = None, numpy_forward(self.policy, policy_params)
            self._std = (np.exp(np.asarray(self.policy.log_std(policy_params), np.float32))
                         if self._gaussian else None)
        else:
            self._packed = PackedPolicy(self.policy, policy_params)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """Add raw ``obs [N, *obs]`` to the obs statistics; returns it normalised (float32)."""
        if self.cfg.norm_obs:
            self._obs_stats.update(obs)
        return self.normalize(obs)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``observe`` without adding ``obs`` to the statistics (a resumed run's first obs)."""
        if not self.cfg.norm_obs:
            return obs.astype(self.obs_dtype)
        return self._obs_stats.normalize(obs, self.cfg.clip_obs, self.cfg.obs_min_var)

    def draw_noise(self, num_steps: int, num_envs: int) -> np.ndarray:
        """The sampling noise of a whole rollout in one call (one call per step costs more):
        standard normal ``[T, N, act]`` (Gaussian head) or uniform ``[T, N, 1]`` (categorical)."""
        if self._gaussian:
            return self.rng.standard_normal((num_steps, num_envs, self.policy.action.dim),
                                            np.float32)
        return self.rng.random((num_steps, num_envs, 1))

    def act(self, t: int, r: Rollout) -> None:
        """Sample the actions of step ``t`` from ``r.obs[t]``."""
        packed = self._packed
        if packed is None:
            sample(self._pi(r.obs[t], r.times[t]), self._std, r.noise[t], r.actions[t],
                   r.env_actions[t], self.low, self.high)
        elif self._gaussian:
            host_act(t, r.obs, r.times, r.noise, r.actions, r.env_actions, packed.flat,
                     packed.layout, self.low, self.high)
        else:
            host_act_categorical(t, r.obs, r.times, r.noise, r.actions, packed.flat,
                                 packed.layout)

    def step(self, t: int, r: Rollout, obs: np.ndarray, reward: np.ndarray,
             done: np.ndarray) -> None:
        """After env step ``t``: record its scaled reward and done, add the new raw ``obs`` to
        the statistics and store it normalised in ``r.obs[t + 1]``, and sample the actions of
        step ``t + 1``: one compiled call for vector policies with a Gaussian head."""
        if self._fused:
            host_step(t, obs, reward, done, *r, self._obs_stats.buf, self._ret_stats.buf,
                      self.ret, self._packed.flat, self._packed.layout, self.low, self.high,
                      self._settings)
            return
        host_observe(t, obs, reward, done, r.obs, r.rewards, r.dones, self._obs_stats.buf,
                     self._ret_stats.buf, self.ret, self._settings)
        if t + 1 < len(r.actions):
            self.act(t + 1, r)

    def state_dict(self) -> dict:
        # the statistics' buffers [mean, m2, count] as they are: m2 rebuilt as var * count
        # from a RunningMeanStd is not bit-equal, and the resumed run would drift
        return {"obs_stats": self._obs_stats.buf.copy(), "ret_stats": self._ret_stats.buf.copy(),
                "ret": self.ret, "rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, d: dict) -> None:
        if "obs_stats" in d:
            self._obs_stats.buf[:] = d["obs_stats"]
            self._ret_stats.buf[:] = d["ret_stats"]
        else:  # checkpoints written before: RunningMeanStd dicts
            self._obs_stats = HostMeanStd(RunningMeanStd.from_dict(d["obs_rms"]))
            self._ret_stats = HostMeanStd(RunningMeanStd.from_dict(d["ret_rms"]))
        self.ret = np.array(d["ret"], np.float64)
        self.rng.bit_generator.state = json.loads(d["rng"])


def collect(envs: HostEnvs, agent: HostAgent, obs_n: np.ndarray, num_steps: int):
    """Run ``num_steps`` steps of every env: ``(batch, next obs_n, [(t, episode), ...])``."""
    r = Rollout.allocate(agent.policy, agent.draw_noise(num_steps, envs.num_envs),
                         agent.obs_dtype)
    r.obs[0] = obs_n
    needs_time = agent.policy.needs_time  # only the Locomotor Net reads t
    if needs_time:
        r.times[0] = envs.episode_time()
    agent.act(0, r)
    finished = []
    bootstrap = agent.cfg.bootstrap_truncation
    if bootstrap:
        truncated = np.zeros((num_steps, envs.num_envs), np.float32)
        final_obs = np.zeros_like(r.obs[:-1])
    for t in range(num_steps):
        obs, reward, done, episodes = envs.step(r.env_actions[t])
        if needs_time:
            r.times[t + 1] = envs.episode_time()
        if bootstrap:  # before agent.step: normalised with the statistics of step t, as SB3
            for ep in episodes:
                if ep.truncated:
                    truncated[t, ep.env_index] = 1.0
                    final_obs[t, ep.env_index] = agent.normalize(ep.final_obs[None])[0]
        agent.step(t, r, obs, reward, done)
        if episodes:
            finished.extend((t, ep) for ep in episodes)
    batch = Batch(r.obs[:-1], r.times[:-1], r.actions, r.rewards, r.dones, r.obs[-1],
                  *((truncated, final_obs) if bootstrap else ()))
    return batch, r.obs[-1], finished


class HostCollector:
    """Host envs + ``HostAgent`` behind the collector interface the training loop uses.

    ``collect(policy_params) -> (Batch, [(t, return, length), ...])``, ``state_dict`` /
    ``load_state_dict`` and ``obs_rms``; ``scn.trainers.jax_collector.JaxCollector`` is the other.
    """

    def __init__(self, envs: HostEnvs, policy: Policy, cfg: PPOConfig, seed: int):
        self.envs, self.cfg = envs, cfg
        self.agent = HostAgent(policy, cfg, envs.num_envs, seed)
        self.obs_n = None

    def start(self) -> None:
        """Begin the first episodes (a resumed run calls ``load_state_dict`` instead)."""
        self.obs_n = self.agent.observe(self.envs.reset())

    @property
    def obs_rms(self) -> RunningMeanStd:
        return self.agent.obs_rms

    def collect(self, pi_params):
        self.agent.set_params(pi_params)
        batch, self.obs_n, finished = collect(self.envs, self.agent, self.obs_n,
                                              self.cfg.num_steps)
        return batch, [(t, ep.ret, ep.length) for t, ep in finished]

    def state_dict(self) -> dict:
        return {"agent": self.agent.state_dict(), "envs": self.envs.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        self.agent.load_state_dict(d["agent"])
        raw_obs = self.envs.load_state_dict(d["envs"])
        self.obs_n = self.agent.normalize(raw_obs)

    def close(self) -> None:
        self.envs.close()


# -- the learner (scn.trainers.base runs the loop) ---------------------------------------------
def make_collector(run: RunSpec, cfg: PPOConfig, family: str = "ppo") -> tuple[Collector, Policy]:
    """``(collector, policy)`` for the run's env and backend (host envs, or XLA for JAX envs);
    ``family``: the policy family (ACKTR's discrete variant reuses this rollout)."""
    from scn.envs import check_env_id, is_jax_env

    if run.backend == "jax":
        check_env_id(run.env_id)
        if cfg.bootstrap_truncation:
            raise ScnError("PPOConfig.bootstrap_truncation needs the final observation of each "
                           "truncated episode, which JAX-native envs do not expose: use a host "
                           "backend (gymnasium, envpool) or leave it off")
        if not is_jax_env(run.env_id):
            from scn.envs import jax_env_ids

            raise ScnError(f"backend 'jax' needs a JAX-native env ({', '.join(jax_env_ids())}); "
                           f"{run.env_id} runs with backend gymnasium or envpool")
        from scn.envs import make_jax_env
        from scn.envs.jax_envs import spaces
        from scn.trainers.jax_collector import JaxCollector

        env = make_jax_env(run.env_id)
        policy = make_policy(run.policy, family, *spaces(env))
        return JaxCollector(env, policy, cfg, run.seed + 1), policy
    envs = make_host_envs(run.env_id, cfg.num_envs, run.seed, run.backend)
    try:
        policy = make_policy(run.policy, family, envs.observation_space, envs.action_space)
    except BaseException:
        envs.close()
        raise
    return HostCollector(envs, policy, cfg, run.seed + 1), policy


def input_masks(policy: Policy, critic, cfg: PPOConfig) -> dict | None:
    """The 0/1 mask over ``{"policy", "critic"}`` params that ``linear_inputs`` and
    ``critic_inputs`` ask for (``linear_input_mask``, ``critic_input_mask``); None when neither
    is set, so the default update is the unmasked one."""
    if not (cfg.linear_inputs or cfg.critic_inputs):
        return None
    if cfg.critic_inputs and policy.spec.cnn:
        raise ScnError(f"{policy.spec.name}'s value head reads its conv trunk, not the "
                       "observation entries: critic_inputs is for vector observations")
    obs_size = int(np.prod(policy.obs_shape))
    pi_mask = (linear_input_mask(policy, cfg.linear_inputs) if cfg.linear_inputs else
               jax.tree.map(lambda x: np.ones(x.shape, np.float32),
                            jax.eval_shape(policy.init, jax.random.key(0))))
    return {"policy": pi_mask,
            "critic": critic_input_mask(critic, obs_size, cfg.critic_inputs or obs_size)}


class PPOLearner:
    """PPO's side of the trainer contract: collect a batch, run the jitted update, log."""

    def __init__(self, run: RunSpec, cfg: PPOConfig):
        if run.total_timesteps < cfg.batch_size:  # the budget is run in whole iterations
            raise ScnError(f"total_timesteps ({run.total_timesteps}) is less than one PPO "
                           f"iteration (PPOConfig.num_envs x num_steps = {cfg.batch_size} env "
                           "steps): raise total_timesteps or lower num_steps")
        self.run, self.cfg = run, cfg
        self.collector, self.policy = make_collector(run, cfg)
        try:
            self._build_update(run, cfg)
        except BaseException:  # the envs are open: close them whatever failed (a refused setting)
            self.collector.close()
            raise

    def _build_update(self, run: RunSpec, cfg: PPOConfig) -> None:
        """The critic, the optimizer, the initial state and the jitted update."""
        cnn = self.policy.spec.cnn
        critic = make_value_head(self.policy.spec) if cnn else make_critic(self.policy.obs_shape)
        self.num_updates = max(1, run.total_timesteps // cfg.batch_size)
        self.total_timesteps = self.num_updates * cfg.batch_size
        optimizer = make_optimizer(cfg, self.num_updates)
        policy = self.policy
        mask = input_masks(policy, critic, cfg)

        @jax.jit  # one compilation instead of one per initializer and eager op
        def init(key):
            key_policy, key_critic = jax.random.split(key)
            pi_params = policy.init(key_policy, cfg.init_out_gain, cfg.init_linear_gain)
            if cnn:  # the value head reads the trunk's features
                _, conv, hidden = policy.apply_features(
                    pi_params, jnp.zeros((1, *policy.obs_shape), jnp.uint8))
                v_params = critic.init(key_critic, conv, hidden)
            else:
                v_params = critic.init(key_critic, jnp.zeros((1, *policy.obs_shape)))
            params = {"policy": pi_params, "critic": v_params}
            if mask is not None:  # the masked input rows start at 0
                params = jax.tree.map(jnp.multiply, params, mask)
            return PPOState(params, optimizer.init(params))

        self.init_state = init  # PRNG key -> PPOState
        self.state = init(jax.random.key(run.seed))
        self.update = make_update(policy, critic, cfg, optimizer, mask)

    def done(self, iteration: int, timesteps: int) -> bool:
        return iteration >= self.num_updates

    def start(self) -> None:
        self.collector.start()

    def iterate(self, iteration: int) -> Iteration:
        cfg = self.cfg
        batch, finished = self.collector.collect(self.state.params["policy"])
        clip = cfg.clip_coef * (1 - iteration / self.num_updates) if cfg.anneal_clip else None
        self.state, metrics = self.update(
            self.state, batch, epoch_permutations(cfg, self.run.seed, iteration),
            *(() if clip is None else (np.float32(clip),)))
        return iteration_record(cfg, self.num_updates, iteration, finished,
                                jax.device_get(metrics), clip)

    def state_dict(self) -> dict[str, Any]:
        return {"ppo": serialization.to_state_dict(self.state), **self.collector.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.state = restore_layout(self.state, state["ppo"], "the checkpoint")
        self.collector.load_state_dict(state)

    def save_policy(self, path: Path, metadata: dict[str, Any]) -> None:
        save_policy(path, self.policy, self.state.params["policy"],
                    self.collector.obs_rms if self.cfg.norm_obs else None, self.cfg.clip_obs,
                    metadata=metadata, obs_min_var=self.cfg.obs_min_var or None)

    def summary_extra(self, iteration: int) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self.collector.close()


def iteration_record(cfg: PPOConfig, num_updates: int, iteration: int,
                     finished: list[tuple[int, float, int]], metrics: dict,
                     clip: float | None = None) -> Iteration:
    """What one PPO iteration hands to the lifecycle, from its finished episodes (rollout step,
    return, length), its update's metrics (host values) and its annealed clip range (if any)."""
    metrics = {k: float(v) for k, v in metrics.items()}
    lr = cfg.learning_rate * ((1 - iteration / num_updates) if cfg.parts.anneal_lr else 1.0)
    extra = {} if clip is None else {"clip_coef": clip}
    return Iteration(
        steps=cfg.batch_size,
        episodes=[((t + 1) * cfg.num_envs, ret, n) for t, ret, n in finished],
        metrics={"learning_rate": lr, **extra,
                 **{k.split("/")[1]: v for k, v in metrics.items()}},
        scalars={**metrics, "charts/learning_rate": lr,
                 **{f"charts/{k}": v for k, v in extra.items()}})


def _stack(trees: list) -> Any:
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def _take(tree, i: int) -> Any:
    return jax.tree.map(lambda x: x[i], tree)


class PPOSeeds:
    """PPO's ``MultiLearner`` for JAX-native envs: several seeds of one cell as one program.

    The seeds' trainer states and rollout carries are stacked on a leading axis; an iteration is
    one jitted call, ``vmap`` over the seeds of rollout + update (the single-seed learner runs
    them as two calls). Seed ``i`` starts from exactly the state its own ``PPOLearner`` would
    (``init(seed)``, the collector's carry of ``seed + 1``), uses its own epoch permutations, and
    its checkpoints have the single-seed layout. Results equal one-by-one runs to float tolerance
    (XLA compiles the batched program differently: tests/unit/test_seeds.py).
    """

    def __init__(self, runs: list[RunSpec], cfg: PPOConfig):
        from scn.trainers.jax_collector import JaxCollector, load_carry

        if runs[0].backend != "jax":
            raise ScnError("PPO trains seeds as one program on backend 'jax' only")
        if cfg.anneal_clip:
            raise ScnError("PPOConfig.anneal_clip is not supported when seeds train as one "
                           "program: train the seeds one by one")
        self.runs, self.cfg = runs, cfg
        self.base = base = PPOLearner(runs[0], cfg)  # validates; its functions serve every seed
        collector = base.collector
        assert isinstance(collector, JaxCollector)
        self._load_carry = load_carry
        self.policy, self.num_updates = base.policy, base.num_updates
        self.total_timesteps = base.total_timesteps
        self.state = _stack([base.state] + [base.init_state(jax.random.key(r.seed))
                                            for r in runs[1:]])
        self.carry = _stack([collector.carry] + [collector.init_carry(r.seed + 1)
                                                 for r in runs[1:]])
        collect, update = collector.collect_fn, base.update

        def one(state: PPOState, carry, perms):
            carry, batch, episodes = collect(state.params["policy"], carry)
            state, metrics = update(state, batch, perms)
            return state, carry, episodes, metrics

        self._iterate = jax.jit(jax.vmap(one))

    def done(self, index: int, iteration: int, timesteps: int) -> bool:
        return iteration >= self.num_updates

    def start(self) -> None:
        pass  # the carries began their first episodes when they were made

    def iterate(self, iteration: int, active: list[bool]) -> list[Iteration | None]:
        from scn.trainers.jax_collector import finished_episodes

        if not all(active):  # every seed runs num_updates iterations in lock step
            raise ScnError("PPOSeeds advances all its seeds together")
        perms = np.stack([epoch_permutations(self.cfg, r.seed, iteration) for r in self.runs])
        self.state, self.carry, episodes, metrics = self._iterate(self.state, self.carry, perms)
        (dones, ep_ret, ep_len), metrics = jax.device_get((episodes, metrics))
        return [iteration_record(self.cfg, self.num_updates, iteration,
                                 finished_episodes(dones[i], ep_ret[i], ep_len[i]),
                                 {k: v[i] for k, v in metrics.items()})
                for i in range(len(self.runs))]

    def state_dict(self, index: int) -> dict[str, Any]:
        from scn.trainers.jax_collector import carry_state_dict

        return {"ppo": serialization.to_state_dict(_take(self.state, index)),
                **carry_state_dict(_take(self.carry, index))}

    def load_state_dicts(self, states: list[dict[str, Any]]) -> None:
        template_state, template_carry = _take(self.state, 0), _take(self.carry, 0)
        self.state = _stack([restore_layout(template_state, st["ppo"], "the checkpoint")
                             for st in states])
        self.carry = _stack([self._load_carry(template_carry, st) for st in states])

    def save_policy(self, index: int, path: Path, metadata: dict[str, Any]) -> None:
        from scn.trainers.jax_collector import host_obs_rms

        save_policy(path, self.policy, _take(self.state, index).params["policy"],
                    host_obs_rms(_take(self.carry, index)) if self.cfg.norm_obs else None,
                    self.cfg.clip_obs, metadata=metadata, obs_min_var=self.cfg.obs_min_var or None)

    def summary_extra(self, index: int, iteration: int) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self.base.close()


TRAINER = Trainer("ppo", PPOConfig, PPOLearner, backends=("gymnasium", "envpool", "jax"),
                  policy_family="ppo",
                  description="PPO with OpenAI Baselines ppo2's MuJoCo defaults (on an Atari "
                              "game, ppo2's Atari settings: ATARI_PPO)",
                  make_multi_learner=PPOSeeds, family_defaults={"atari": ATARI_PPO})
