"""Rollouts of JAX-native envs inside XLA: PPO's ``--backend jax``, ES's ``--es.evaluator jax``.

PPO: ``JaxCollector.collect`` is one jitted ``lax.scan`` over ``num_steps`` batched env steps that
samples actions, steps and auto-resets the envs, updates the observation and return statistics
(Baselines' VecNormalize as ``scn.running_stats`` defines it, as the host agent does) and returns
the same ``rollout.Batch`` the host collector builds, plus the finished episodes. The whole carry
(env states, keys, statistics) is checkpointed, so a resumed run continues bit for bit.

ES: ``JaxEvaluator`` plays every member of a generation as one batch of envs, one episode each,
with the members' policies applied through ``vmap`` over their parameter vectors; the members'
vectors and the frozen observation normaliser are those of the host evaluator
(``scn.trainers.evaluators``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from scn.envs import make_jax_env
from scn.policies import make_policy, ravel
from scn.running_stats import RunningMeanStd, observe, scale_reward
from scn.trainers.evaluators import MemberResults, ObsNormalizer, member_thetas
from scn.trainers.rollout import Batch


def _is_key(x) -> bool:
    return hasattr(x, "dtype") and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def to_host(tree) -> Any:
    """A pytree with typed PRNG keys replaced by their raw data, as numpy (for checkpoints)."""
    return jax.tree.map(lambda x: np.asarray(jax.random.key_data(x) if _is_key(x) else x), tree)


def from_host(template, tree) -> Any:
    """Inverse of ``to_host`` given a template pytree of the same structure."""
    return jax.tree.map(lambda t, x: jax.random.wrap_key_data(jnp.asarray(x)) if _is_key(t)
                        else jnp.asarray(x, t.dtype), template, tree)


class Carry(NamedTuple):
    """Everything a PPO rollout carries from one step (and iteration) to the next."""

    env_state: Any
    obs_n: jax.Array  # [B, obs] normalised observation the policy sees next
    obs_rms: RunningMeanStd
    ret_rms: RunningMeanStd
    ret: jax.Array  # [B] running discounted return, for reward scaling
    ep_return: jax.Array  # [B] raw return of the episode in progress
    ep_length: jax.Array  # [B]
    key: jax.Array


class JaxCollector:
    """The PPO collector for a JAX-native env (same role as ``ppo.collect`` + ``HostAgent``)."""

    def __init__(self, env, policy, cfg, seed: int):
        """``env``: a functional env (``scn.envs.make_jax_env``); ``cfg``: a ``PPOConfig``."""
        self.env = env
        self.policy, self.cfg, n = policy, cfg, cfg.num_envs
        low, high = np.float32(env.action_low), np.float32(env.action_high)
        clip_obs, clip_r = cfg.clip_obs, cfg.clip_reward
        parts = cfg.parts  # the protocol's: clip the actions? reset the running return?

        def observe_obs(obs_rms, obs):
            if not cfg.norm_obs:
                return obs_rms, obs
            obs_rms, obs_n = observe(obs_rms, obs, clip_obs, cfg.obs_min_var)
            return obs_rms, obs_n.astype(jnp.float32)

        def step(pi_params, c: Carry, _):
            key, k_act, k_env = jax.random.split(c.key, 3)
            times = (c.env_state.t * env.dt).astype(jnp.float32)
            action = policy.dist(pi_params, c.obs_n, times).sample(k_act)
            env_action = jnp.clip(action, low, high) if parts.clip_actions else action
            env_state, obs, reward, done, _ = env.autoreset_step_batch(
                c.env_state, env_action, jax.random.split(k_env, n))
            ep_return, ep_length = c.ep_return + reward, c.ep_length + 1
            ret, ret_rms, scaled = c.ret, c.ret_rms, reward
            if cfg.norm_reward:
                ret_rms, ret, scaled = scale_reward(ret_rms, ret, reward, done, cfg.gamma, clip_r,
                                                    reset=parts.reset_return)
            obs_rms, obs_n = observe_obs(c.obs_rms, obs)
            out = (c.obs_n, times, action, scaled, done.astype(jnp.float32), ep_return, ep_length)
            keep = 1 - done.astype(jnp.int32)
            c = Carry(env_state, obs_n, obs_rms, ret_rms, ret, ep_return * keep, ep_length * keep,
                      key)
            return c, out

        @jax.jit
        def collect(pi_params, c: Carry):
            c, (obs, times, actions, rewards, dones, ep_ret, ep_len) = jax.lax.scan(
                lambda c, x: step(pi_params, c, x), c, None, length=cfg.num_steps)
            return c, Batch(obs, times, actions, rewards, dones, c.obs_n), (dones, ep_ret,
                                                                            ep_len)

        def init(seed):
            key_env, key = jax.random.split(jax.random.key(seed))
            env_state, obs = env.reset_batch(jax.random.split(key_env, n))
            obs_rms, obs_n = observe_obs(RunningMeanStd(jnp.zeros(env.obs_size), jnp.ones(
                env.obs_size), jnp.float32(1e-4)), obs)
            return Carry(env_state, obs_n, obs_rms, RunningMeanStd(jnp.float32(0.0), jnp.float32(
                1.0), jnp.float32(1e-4)), jnp.zeros(n), jnp.zeros(n), jnp.zeros(n, jnp.int32), key)

        self._collect = collect
        self._init = jax.jit(init)
        self.carry = self._init(seed)

    def init_carry(self, seed: int) -> Carry:
        """The carry a collector built with ``seed`` starts from (another seed's, for
        ``ppo.PPOSeeds``)."""
        return self._init(seed)

    @property
    def collect_fn(self):
        """The jitted rollout ``(policy params, carry) -> (carry, Batch, (dones, episode returns,
        episode lengths) [T, B])``."""
        return self._collect

    @property
    def obs_rms(self) -> RunningMeanStd:
        return host_obs_rms(self.carry)

    def start(self) -> None:
        """The first episodes began at construction (a resumed run loads its carry instead)."""

    def close(self) -> None:
        pass

    def collect(self, pi_params):
        """One iteration's rollout: ``(Batch, [(t, return, length), ...])`` of finished episodes."""
        self.carry, batch, episodes = self._collect(pi_params, self.carry)
        return batch, finished_episodes(*jax.device_get(episodes))

    def state_dict(self) -> dict:
        return carry_state_dict(self.carry)

    def load_state_dict(self, d: dict) -> None:
        self.carry = load_carry(self.carry, d)


def finished_episodes(dones: np.ndarray, ep_ret: np.ndarray, ep_len: np.ndarray
                      ) -> list[tuple[int, float, int]]:
    """``[(t, return, length), ...]`` of the episodes that ended in a rollout (``[T, B]``)."""
    ts, envs = np.nonzero(dones)
    return [(int(t), float(ep_ret[t, i]), int(ep_len[t, i])) for t, i in
            zip(ts, envs, strict=True)]


def host_obs_rms(carry: Carry) -> RunningMeanStd:
    """The observation statistics of a carry, as float64 numpy (saved with the policy)."""
    m = carry.obs_rms
    return RunningMeanStd(np.asarray(m.mean, np.float64), np.asarray(m.var, np.float64),
                          float(m.count))


def carry_state_dict(carry: Carry) -> dict:
    """A collector's part of the checkpoint."""
    return {"carry": serialization.to_state_dict(to_host(carry))}


def load_carry(template: Carry, d: dict) -> Carry:
    """Inverse of ``carry_state_dict``, given a carry of the same layout."""
    return from_host(template, serialization.from_state_dict(to_host(template), d["carry"]))


class JaxEvaluator:
    """ES members evaluated inside XLA: one batch of envs, one episode per member.

    The scan always runs the env's full time limit; members that finished early are masked out.
    """

    def __init__(self, env_id: str, policy_spec: str):
        from scn.envs.jax_envs import spaces

        self.env = env = make_jax_env(env_id)
        self.policy = policy = make_policy(policy_spec, "es", *spaces(env))
        _, unravel = ravel(policy.init(jax.random.key(0)))
        continuous = policy.action.kind != "discrete"

        def act(theta, obs, t, key, noise_std):
            out = policy.apply(unravel(theta), obs[None], t[None])[0]
            if continuous:  # training rollouts' action noise, before the clip to the bounds
                out = out + noise_std * jax.random.normal(key, out.shape)
            return policy.postprocess(out, jnp)

        @jax.jit
        def rollout(thetas, keys, noise_keys, record, mean, var, clip, min_var, noise_std):
            """``thetas [M, n]``, ``keys [M]`` -> returns, lengths, obs count/sum/sumsq."""
            m = thetas.shape[0]
            state, obs = env.reset_batch(keys)

            def step(c, t):
                state, obs, alive, ret, length, cnt, s, sq = c
                w = (alive & record).astype(jnp.float32)[:, None]
                cnt, s, sq = cnt + w[:, 0], s + w * obs, sq + w * obs * obs
                z = ObsNormalizer.of(mean, var, clip, min_var)(obs)
                times = (state.t * env.dt).astype(jnp.float32)
                step_keys = jax.vmap(jax.random.fold_in, (0, None))(noise_keys, t)
                a = jax.vmap(act, (0, 0, 0, 0, None))(thetas, z.astype(jnp.float32), times,
                                                      step_keys, noise_std)
                state, obs, reward, done, _ = env.step_batch(state, a)
                ret = ret + reward * alive
                length = length + alive
                alive = alive & ~done.astype(bool)
                return (state, obs, alive, ret, length, cnt, s, sq), None

            zeros = jnp.zeros((m, env.obs_size))
            c0 = (state, obs, jnp.ones(m, bool), jnp.zeros(m), jnp.zeros(m, jnp.int32),
                  jnp.zeros(m), zeros, zeros)
            c, _ = jax.lax.scan(step, c0, jnp.arange(env.max_steps))
            return c[3:]

        self._rollout = rollout
        # several seeds' populations at once: the same rollout, vmapped over a leading seed axis
        self._rollout_many = jax.jit(jax.vmap(rollout, (0, 0, 0, 0, 0, 0, None, None, None)))

    @staticmethod
    def _inputs(task) -> tuple:
        """The rollout's array arguments for one task."""
        h = len(task.noise_seeds)
        members = np.arange(2 * h)
        thetas = member_thetas(task, members)
        seeds = np.concatenate([task.episode_seeds, task.episode_seeds])
        keys = jax.vmap(jax.random.key)(jnp.asarray(seeds, jnp.uint32))
        # each member's noise stream: its episode key folded with its index (as on the host)
        noise_keys = jax.vmap(jax.random.fold_in)(keys, jnp.asarray(members, jnp.uint32))
        return (jnp.asarray(thetas, jnp.float32), keys, noise_keys, jnp.asarray(task.record_obs),
                jnp.asarray(task.obs_mean, jnp.float32), jnp.asarray(task.obs_var, jnp.float32))

    @staticmethod
    def _results(task, out) -> MemberResults:
        ret, length, cnt, s, sq = out
        return MemberResults(np.arange(task.population), np.asarray(ret, np.float64),
                             np.asarray(length, np.int64), np.asarray(cnt, np.int64),
                             np.asarray(s, np.float64), np.asarray(sq, np.float64))

    def evaluate(self, task):
        out = jax.device_get(self._rollout(*self._inputs(task), task.obs_clip, task.obs_min_var,
                                           task.action_noise))
        return self._results(task, out)

    def evaluate_many(self, tasks: list) -> list[MemberResults]:
        """``evaluate`` of several tasks (one per seed: same population, clip, variance floor
        and action noise) as one XLA call."""
        t0 = tasks[0]
        if any((t.population, t.obs_clip, t.obs_min_var, t.action_noise)
               != (t0.population, t0.obs_clip, t0.obs_min_var, t0.action_noise) for t in tasks):
            raise ValueError("evaluate_many: the tasks must share population and settings")
        inputs = [self._inputs(t) for t in tasks]
        stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *inputs)
        out = jax.device_get(self._rollout_many(*stacked, t0.obs_clip, t0.obs_min_var,
                                                t0.action_noise))
        return [self._results(t, jax.tree.map(lambda x, i=i: x[i], out))
                for i, t in enumerate(tasks)]

    def close(self) -> None:
        pass
