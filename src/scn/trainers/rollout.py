"""What the trainers' collectors produce and the loop that plays whole evaluation episodes.

``Batch`` is one iteration of on-policy experience, the same record from every collector: the
host loop over a Gymnasium or envpool vector env (``scn.trainers.ppo.HostCollector``) and the
jitted ``lax.scan`` over a JAX-native env (``scn.trainers.jax_collector.JaxCollector``). A
``Collector`` is what a trainer's update loop talks to; ``play_episodes`` runs a trained policy
for whole episodes (the ES probe, ``scn eval``, the sweeps' test-time evaluations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import gymnasium as gym
import jax
import numpy as np

from scn.errors import ScnError
from scn.policies import InferencePolicy
from scn.policies.modules import View
from scn.running_stats import RunningMeanStd


class Batch(NamedTuple):
    """One iteration's rollout, ``[T, N, ...]``: normalised obs, scaled rewards.

    Values and the behaviour policy's log-probs are not collected per step: the update computes
    them in one batched call with the same params the rollout used (same numbers, no per-step cost).
    """

    obs: jax.Array
    times: jax.Array  # seconds since episode start (Locomotor input)
    actions: jax.Array
    rewards: jax.Array
    dones: jax.Array
    last_obs: jax.Array  # [N, *obs], the observation after the last step
    # PPOConfig.bootstrap_truncation only (else None): 1 where the step ended its episode by a
    # time limit, and that episode's normalised final observation (0 elsewhere)
    truncated: jax.Array | None = None  # [T, N]
    final_obs: jax.Array | None = None  # [T, N, *obs]


# (step index t within the rollout, raw return, length) of an episode that ended at step t
FinishedEpisode = tuple[int, float, int]


class Collector(Protocol):
    """Produces ``Batch`` es for an on-policy trainer; its state is part of the checkpoint."""

    def start(self) -> None:
        """Begin the first episodes (a resumed run calls ``load_state_dict`` instead)."""

    def collect(self, policy_params: Any) -> tuple[Batch, list[FinishedEpisode]]:
        """One iteration's rollout with these policy parameters."""

    @property
    def obs_rms(self) -> RunningMeanStd:
        """The observation statistics (saved with the policy)."""

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class EpisodeResults:
    returns: list[float]
    lengths: list[int]

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))


def play_episodes(policy: InferencePolicy, env: gym.Env, episodes: int = 10,
                  action_noise: float = 0.0, obs_noise: float = 0.0, view: View = "full",
                  seed: int = 0, stochastic: bool = False) -> EpisodeResults:
    """Play ``episodes`` episodes (reset seeds ``seed, seed + 1, ...``), deterministic by default.

    Gaussian noise of std ``action_noise`` is added to each action before it is clipped to the
    action space; noise of std ``obs_noise`` to each raw observation, before the policy's own
    normalisation (a noisy sensor). ``stochastic``: actions are drawn from the policy's
    distribution (``InferencePolicy.sample``: PPO / ACKTR) instead of its mean / argmax. All
    draws come from one generator seeded with ``seed``.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) or episodes < 1:
        raise ScnError(f"episodes must be an integer of at least 1, got {episodes!r}")
    for name, std in (("action_noise", action_noise), ("obs_noise", obs_noise)):
        if isinstance(std, bool) or not isinstance(std, int | float | np.floating) \
                or not math.isfinite(std) or std < 0:
            raise ScnError(f"{name} is a noise std: it must be finite and non-negative, "
                           f"got {std!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ScnError(f"seed must be a non-negative integer, got {seed!r}")
    policy.policy.check_view(view)
    if stochastic and (policy.policy.head == "deterministic" or not hasattr(policy, "sample")):
        raise ScnError("stochastic evaluation samples the action distribution of a PPO or ACKTR "
                       f"policy; this {policy.policy.spec.name} policy is deterministic (ES) or "
                       "a sum of policies")
    rng = np.random.default_rng(seed)
    dt = float(getattr(env.unwrapped, "dt", 1.0))
    box = policy.policy.action.kind == "box"
    if action_noise and not box:
        raise ScnError("action noise needs a continuous action space")
    low, high = (np.asarray(policy.policy.action.low), np.asarray(policy.policy.action.high)) \
        if box else (None, None)
    returns, lengths = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        policy.reset()
        total, steps, done = 0.0, 0, False
        while not done:
            if obs_noise:
                obs = obs + obs_noise * rng.standard_normal(np.shape(obs))
            if stochastic:
                action = policy.sample(obs, rng, steps * dt, view)
            if box:
                if not stochastic:
                    action = policy.raw(obs, steps * dt, view)
                if action_noise:
                    action = action + action_noise * rng.standard_normal(action.shape)
                action = np.clip(action, low, high)
            else:
                action = int(action if stochastic else policy.act(obs, steps * dt, view))
            obs, reward, terminated, truncated, _ = env.step(action)
            total, steps = total + float(reward), steps + 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(steps)
    return EpisodeResults(returns, lengths)
