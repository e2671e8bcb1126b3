"""Host-side vector envs for CPU simulators, behind one small interface.

Both backends step ``num_envs`` envs with one call, reset finished episodes in the same step (the
returned observation is then the first one of the new episode, as in Baselines), and report
finished episodes with their raw return and length.

* ``GymnasiumEnvs``: a Python loop over Gymnasium envs. Every episode is reset with a seed drawn
  from our own generator and the actions since that reset are recorded, so ``state_dict`` /
  ``load_state_dict`` rebuild the exact simulator state by replay: a resumed run continues bit for
  bit (deterministic simulators, same machine).
* ``EnvpoolEnvs``: envpool's C++ threads (``--backend envpool``). envpool fixes its seeds at
  creation and has no state access, so a resumed run starts fresh episodes (documented).

JAX-native envs need no host vector env: their trainers step them inside XLA
(``scn.trainers.jax_collector``).
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from scn.envs.ids import SEPARATOR
from scn.envs.make import family_name, make_env
from scn.errors import ScnError, require

# "jax": JAX-native envs stepped inside XLA by the trainer itself
Backend = Literal["gymnasium", "envpool", "jax"]
BACKENDS = ("gymnasium", "envpool", "jax")


@dataclass(frozen=True)
class Episode:
    """A finished training episode; ``final_obs`` is its last observation (before the reset)
    where it was cut by a time limit rather than terminated (``truncated``)."""

    env_index: int
    ret: float
    length: int
    truncated: bool = False
    final_obs: np.ndarray | None = None


class HostEnvs(ABC):
    """Interface of the host backends; see the module docstring."""

    num_envs: int
    observation_space: gym.Space
    action_space: gym.Space
    dt: float  # seconds per env step (Locomotor time input)

    _lengths: np.ndarray | list[int]

    @abstractmethod
    def reset(self) -> np.ndarray:
        """Start every env; ``[N, *obs]``."""

    @abstractmethod
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  list[Episode]]:
        """``actions [N, ...]`` -> ``(obs [N, *obs], rewards [N], dones [N], episodes)``.

        ``episodes`` are the episodes that ended with this step. The arrays may be reused by the
        next call (copy what you keep); ``actions[i]`` may be kept (episode replay), so pass
        rows that are not overwritten later.
        """

    def episode_time(self) -> np.ndarray:
        """Seconds since each env's episode began, ``[N]``."""
        return np.asarray(self._lengths, np.float32) * np.float32(self.dt)

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """What ``load_state_dict`` needs to rebuild the envs' current state."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> np.ndarray:
        """Restore a ``state_dict``; returns the current observations ``[N, *obs]``."""

    @abstractmethod
    def close(self) -> None:
        """Release the simulators."""


def _dt(env: gym.Env) -> float:
    return float(getattr(env.unwrapped, "dt", 1.0))


class GymnasiumEnvs(HostEnvs):
    def __init__(self, env_id: str, num_envs: int, seed: int):
        self.envs = [make_env(env_id) for _ in range(num_envs)]
        self.num_envs = num_envs
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self.dt = _dt(self.envs[0])
        self._obs_shape = self.observation_space.shape
        self._rng = np.random.default_rng(seed)
        self._seeds = [0] * num_envs
        self._actions: list[list] = [[] for _ in range(num_envs)]
        # Python lists: per-env scalar updates on them cost a tenth of numpy item access
        self._returns = [0.0] * num_envs
        self._lengths = [0] * num_envs
        # step's outputs, reused by every step (allocating them costs more than the bookkeeping)
        self._out = (np.empty((num_envs, *self._obs_shape)), np.zeros(num_envs),
                     np.zeros(num_envs, bool))

    def _reset_one(self, i: int) -> np.ndarray:
        self._seeds[i] = int(self._rng.integers(2**31))
        self._actions[i] = []
        self._returns[i], self._lengths[i] = 0.0, 0
        return self.envs[i].reset(seed=self._seeds[i])[0]

    def reset(self) -> np.ndarray:
        return np.stack([self._reset_one(i) for i in range(self.num_envs)])

    def step(self, actions):
        obs, rewards, dones = self._out
        episodes = []
        for i in range(self.num_envs):
            action = actions[i]
            o, r, terminated, truncated, _ = self.envs[i].step(action)
            self._actions[i].append(action)
            self._returns[i] += r
            self._lengths[i] += 1
            rewards[i] = r
            dones[i] = done = terminated or truncated
            if done:
                cut = bool(truncated and not terminated)
                episodes.append(Episode(i, float(self._returns[i]), self._lengths[i], cut,
                                        np.array(o) if cut else None))
                o = self._reset_one(i)
            obs[i] = o
        return obs, rewards, dones, episodes

    def state_dict(self):
        return {
            "rng": json.dumps(self._rng.bit_generator.state),
            "seeds": list(self._seeds),
            "actions": [np.asarray(a) for a in self._actions],
        }

    def load_state_dict(self, state):
        self._rng.bit_generator.state = json.loads(state["rng"])
        obs = []
        for i, env in enumerate(self.envs):
            self._seeds[i] = int(state["seeds"][i])
            o = env.reset(seed=self._seeds[i])[0]
            actions = list(state["actions"][i])
            self._actions[i], self._returns[i], self._lengths[i] = [], 0.0, 0
            for action in actions:  # replay the episode in progress
                o, r, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    raise ScnError("replaying the checkpointed episode ended it early: the "
                                   "simulator is not deterministic here, cannot resume exactly")
                self._actions[i].append(action)
                self._returns[i] += r
                self._lengths[i] += 1
            obs.append(o)
        return np.stack(obs)

    def close(self):
        for env in self.envs:
            env.close()


class EnvpoolEnvs(HostEnvs):
    def __init__(self, env_id: str, num_envs: int, seed: int):
        require("envpool", "envpool", "backend 'envpool'")
        import envpool

        if SEPARATOR in env_id:
            raise ScnError(f"envpool takes no Gymnasium keyword arguments ({env_id!r}); use "
                           "backend 'gymnasium'")
        if env_id not in envpool.list_all_envs():
            raise ScnError(f"envpool has no task {env_id!r}; use backend 'gymnasium'")
        self.env = envpool.make_gymnasium(env_id, num_envs=num_envs, seed=seed)
        self.num_envs = num_envs
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.dt = _dt(make_env(env_id))
        self._returns = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, np.int64)

    def reset(self):
        self._returns[:], self._lengths[:] = 0.0, 0
        return self.env.reset()[0]

    def step(self, actions):
        obs, rewards, terminated, truncated, _ = self.env.step(np.asarray(actions))
        dones = terminated | truncated
        self._returns += rewards
        self._lengths += 1
        cut = truncated & ~terminated
        episodes = [Episode(int(i), float(self._returns[i]), int(self._lengths[i]), bool(cut[i]),
                            np.array(obs[i]) if cut[i] else None)
                    for i in np.flatnonzero(dones)]
        if episodes:
            # envpool resets on the *next* step; reset now so the returned obs starts the new
            # episode, as with the gymnasium backend.
            ids = np.flatnonzero(dones)
            obs = obs.copy()
            obs[ids] = self.env.reset(env_id=ids)[0]
            self._returns[ids], self._lengths[ids] = 0.0, 0
        return obs, rewards, dones, episodes

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        return self.reset()

    def close(self):
        self.env.close()


def make_host_envs(env_id: str, num_envs: int, seed: int,
                   backend: Backend = "gymnasium") -> HostEnvs:
    if num_envs < 1:
        raise ScnError(f"num_envs must be at least 1, got {num_envs}")
    if backend == "gymnasium":
        if family_name(env_id) == "atari":  # DeepMind's training preprocessing, games as episodes
            from scn.envs.atari import AtariEnvs

            return AtariEnvs(env_id, num_envs, seed)
        return GymnasiumEnvs(env_id, num_envs, seed)
    if backend == "envpool":
        return EnvpoolEnvs(env_id, num_envs, seed)
    if backend == "jax":
        raise ScnError("backend 'jax' runs JAX-native envs inside XLA; it has no host envs")
    raise ScnError(f"unknown backend {backend!r}: accepted: {', '.join(BACKENDS)}")
