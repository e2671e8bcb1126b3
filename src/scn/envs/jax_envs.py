"""JAX-native envs: one registry of env ids, and their Gymnasium faces.

A JAX-native env is a functional env object (``scn.envs.driving`` builds them) with pure
``reset(key) -> state, obs`` and ``step(state, action) -> state, obs, reward, done, info``, their
batched forms ``reset_batch(keys)`` / ``step_batch(state, actions)`` / ``autoreset_step_batch(
state, actions, keys)``, and ``obs_size``, ``act_size``, ``action_low``, ``action_high``, ``dt``,
``max_steps``. Trainers run them inside ``jit`` (``--backend jax``); everything else sees them
through Gymnasium:

* ``gymnasium.make("scn/Merge-v1")`` (after ``import scn.envs``) gives ``JaxGymEnv``: one env,
  one jitted step per call;
* ``gymnasium.make_vec("scn/Merge-v1", num_envs=N, vectorization_mode="vector_entry_point")``
  gives ``JaxVectorEnv``: N envs advanced by one batched jitted step, reset in the same step
  they finish (Gymnasium's ``SAME_STEP`` autoreset).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from scn.envs.ids import base_env_id, split_env_id
from scn.errors import ScnError

# env id -> (factory, keyword arguments); "module:function" factories are imported lazily (JAX is
# not free to load)
_REGISTRY: dict[str, tuple[str | Callable, dict[str, Any]]] = {
    "scn/UnprotectedLeftTurn-v1": ("scn.envs.driving:make_driving_env", {"scenario": "left_turn"}),
    "scn/Merge-v1": ("scn.envs.driving:make_driving_env", {"scenario": "merge"}),
}

# ids whose episodes changed: refused with the id that replaced them (-v1: the left turn's
# traffic comes in platoons, docs/driving.md; Merge is unchanged but bumped with it)
RETIRED_IDS: dict[str, str] = {"scn/UnprotectedLeftTurn-v0": "scn/UnprotectedLeftTurn-v1",
                               "scn/Merge-v0": "scn/Merge-v1"}


def register_jax_env(env_id: str, factory: str | Callable, **kwargs: Any) -> None:
    """Add a JAX-native env id (``factory``: a function or ``"module:function"``) and register it
    with Gymnasium."""
    _REGISTRY[env_id] = (factory, kwargs)
    _gym_register(env_id)


def is_jax_env(env_id: str) -> bool:
    """Whether an id (keyword arguments aside) names a JAX-native env."""
    return base_env_id(env_id) in _REGISTRY


def jax_env_ids() -> list[str]:
    return sorted(_REGISTRY)


def make_jax_env(env_id: str, **overrides: Any):
    """The functional env of a JAX-native id; ``overrides`` and the id's own keyword arguments
    (``scn/Merge-v1@num_traffic=4``) are scenario parameters."""
    base, own = split_env_id(env_id)
    if base not in _REGISTRY:
        raise ScnError(f"{env_id!r} is not a JAX-native env: accepted: {', '.join(jax_env_ids())}")
    import importlib

    factory, kwargs = _REGISTRY[base]
    kwargs = {**kwargs, **own}
    if isinstance(factory, str):
        module, name = factory.split(":")
        factory = getattr(importlib.import_module(module), name)
    return factory(**{**kwargs, **overrides})


def spaces(fenv) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """(observation_space, action_space) of one env of a functional env."""
    return (gym.spaces.Box(-np.inf, np.inf, (fenv.obs_size,), np.float32),
            gym.spaces.Box(fenv.action_low, fenv.action_high, (fenv.act_size,), np.float32))


class JaxGymEnv(gym.Env):
    """A JAX-native env as a ``gymnasium.Env``: one jitted step per call.

    Actions outside the bounds are clipped by the simulator; a NaN or infinite action raises a
    ``ScnError`` (a ``ValueError``). ``render_mode="rgb_array"`` renders top-down frames.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, env_id: str, render_mode: str | None = None, **overrides: Any):
        import jax

        self.env_id = env_id
        self.fenv = make_jax_env(env_id, **overrides)
        self.observation_space, self.action_space = spaces(self.fenv)
        self.dt = float(self.fenv.dt)
        if render_mode not in (None, "rgb_array"):
            raise ScnError(f"render_mode {render_mode!r}: accepted: rgb_array")
        self.render_mode = render_mode
        self._reset = jax.jit(self.fenv.reset)
        self._step = jax.jit(self.fenv.step)
        self.state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        import jax

        super().reset(seed=seed)
        # a seeded reset starts from jax.random.key(seed), as the XLA rollouts do for that seed
        key = jax.random.key(seed if seed is not None else int(self.np_random.integers(2**31)))
        self.state, obs = self._reset(key)
        return np.asarray(obs), {}

    def step(self, action):
        import jax

        if self.state is None:
            raise ScnError("call reset() before step()")
        a = np.asarray(action, np.float32).reshape(self.fenv.act_size)
        if not np.all(np.isfinite(a)):
            raise ScnError(f"{self.env_id}: action {a.tolist()} is not finite")
        self.state, obs, reward, done, info = self._step(self.state, a)
        obs, reward, info = jax.device_get((obs, reward, info))
        truncated = bool(info["truncated"])
        terminated = bool(done) and not truncated
        return obs, float(reward), terminated, truncated, {k: v.item() for k, v in info.items()}

    def render(self):
        if self.render_mode != "rgb_array" or self.state is None:
            return None
        from scn.envs.driving.render import render_frame

        return np.asarray(render_frame(self.fenv, self.state))


class JaxVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies advanced by one batched jitted step; finished envs reset in that step.

    Returned observations of finished envs are the first of their new episode (``SAME_STEP``
    autoreset); ``infos`` holds the finished step's per-env flags (``crash``, ``goal``,
    ``truncated``, ``progress``) and, in a step where some env finished, Gymnasium's
    ``final_obs`` (object array: the last observation of each finished episode, None elsewhere)
    with its mask ``_final_obs``. The final observations are recomputed by a second (plain)
    batched step from the previous state, so a step where an env finishes costs about twice as
    much; the in-XLA trainers never pay this.
    """

    metadata: ClassVar[dict] = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, env_id: str, num_envs: int = 1, **overrides: Any):
        import jax

        if num_envs < 1:
            raise ScnError(f"num_envs must be at least 1, got {num_envs}")
        self.env_id = env_id
        self.fenv = make_jax_env(env_id, **overrides)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = spaces(self.fenv)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                              num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.dt = float(self.fenv.dt)
        self._reset = jax.jit(self.fenv.reset_batch)
        self._step = jax.jit(self.fenv.autoreset_step_batch)
        self._final_obs = jax.jit(lambda state, actions: self.fenv.step_batch(state, actions)[1])
        self._key = None
        self.state = None

    def _keys(self):
        import jax

        self._key, sub = jax.random.split(self._key)
        return jax.random.split(sub, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        import jax

        if seed is not None or self._key is None:
            seed = int(np.random.default_rng(seed).integers(2**31)) if seed is None else seed
            self._key = jax.random.key(seed)
        self.state, obs = self._reset(self._keys())
        return np.asarray(obs), {}

    def step(self, actions):
        import jax

        if self.state is None:
            raise ScnError("call reset() before step()")
        a = np.asarray(actions, np.float32).reshape(self.num_envs, self.fenv.act_size)
        if not np.all(np.isfinite(a)):
            raise ScnError(f"{self.env_id}: actions contain NaN or inf")
        previous = self.state
        self.state, obs, reward, done, info = self._step(previous, a, self._keys())
        obs, reward, done, info = jax.device_get((obs, reward, done, info))
        infos, done = dict(info), done.astype(bool)
        if done.any():  # the transition is a function of (state, actions): recompute it
            last = np.asarray(self._final_obs(previous, a))
            infos["final_obs"] = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                infos["final_obs"][i] = last[i]
            infos["_final_obs"] = done
        truncated = info["truncated"].astype(bool)
        return obs, reward.astype(np.float64), done & ~truncated, truncated, infos


def make_gym_env(env_id: str, **kwargs: Any) -> JaxGymEnv:
    return JaxGymEnv(env_id, **kwargs)


def make_gym_vector_env(env_id: str, num_envs: int = 1, **kwargs: Any) -> JaxVectorEnv:
    return JaxVectorEnv(env_id, num_envs, **kwargs)


def _gym_register(env_id: str) -> None:
    if env_id in gym.registry:
        return
    gym.register(id=env_id, entry_point="scn.envs.jax_envs:make_gym_env",
                 vector_entry_point="scn.envs.jax_envs:make_gym_vector_env",
                 kwargs={"env_id": env_id}, disable_env_checker=True)


def register_all() -> None:
    for env_id in _REGISTRY:
        _gym_register(env_id)
