"""One place that turns an env id into a Gymnasium env: env families, with clear errors.

An ``EnvFamily`` says how its ids are recognised, which module and pip extra its simulator needs,
how its ids are registered with Gymnasium, and what is done to each env made (setup, wrappers).
``make_env``, the vector envs (``scn.envs.vector``) and the missing-extra messages all read
``FAMILIES``; a new family (e.g. Atari preprocessing) is one ``register_family``
call. Ids of no family are plain Gymnasium ids (classic control, anything the user registered).
An id may carry keyword arguments for ``gymnasium.make`` (``Ant-v5@include_cfrc_ext_in_observation=
False``, ``scn.envs.ids``); families match, check and register the id without them.
"""

from __future__ import annotations

import difflib
import importlib
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym

from scn.envs.ids import base_env_id, split_env_id
from scn.envs.jax_envs import RETIRED_IDS
from scn.errors import ScnError, require


@dataclass(frozen=True)
class EnvFamily:
    """A family of env ids that share a simulator."""

    name: str
    matches: Callable[[str], bool]
    """Whether an env id belongs to the family (checked before the id is known to Gymnasium)."""
    module: str | None = None
    """The module the simulator needs (None: nothing beyond the base install)."""
    extra: str | None = None
    """The ``scn`` pip extra that installs ``module``."""
    register: Callable[[], None] | None = None
    """Registers the family's ids with Gymnasium (called before each lookup; must be idempotent)."""
    setup: Callable[[], None] | None = None
    """Called before each env is made (process-wide settings of the simulator)."""
    wrap: Callable[[gym.Env], gym.Env] | None = None
    """Wrappers every env of the family gets."""
    check: Callable[[str], None] | None = None
    """Refuses an id of the family that names nothing (a ScnError with the closest names)."""

    def prepare(self, env_id: str) -> None:
        """Import the simulator (or say which extra installs it) and register the ids."""
        if self.module is not None:
            require(self.module, self.extra or "dev", env_id)
        if self.register is not None:
            self.register()


_MUJOCO_NAMES = ("Ant", "HalfCheetah", "Hopper", "Humanoid", "HumanoidStandup", "InvertedPendulum",
                 "InvertedDoublePendulum", "Pusher", "Reacher", "Swimmer", "Walker2d")


def _quiet_mujoco() -> None:
    """Drop the one MuJoCo warning Gymnasium's v5 XML files trigger under mujoco 4.

    MuJoCo's default handler prints "compiler attribute 'settotalmass' is deprecated" at every
    env creation and appends it to MUJOCO_LOG.TXT in the working directory (an ES population
    creates dozens of envs). Every other MuJoCo warning still reaches Python's ``warnings``.
    """
    import mujoco

    def handler(message: str) -> None:
        if "'settotalmass' is deprecated" not in message:
            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)

    mujoco.set_mju_user_warning(handler)


def _register_ale() -> None:
    gym.register_envs(importlib.import_module("ale_py"))


def _pybullet():
    return importlib.import_module("scn.envs.pybullet")


def _check_atari(env_id: str) -> None:
    from scn.envs.atari import check_atari_id

    check_atari_id(env_id)


def _wrap_atari(env: gym.Env) -> gym.Env:
    """DeepMind's preprocessing for evaluation (whole games, raw scores); training vector envs
    add episodic life and reward clipping (``scn.envs.atari``)."""
    from scn.envs.atari import wrap_deepmind

    return wrap_deepmind(env, training=False)


def _register_driving() -> None:
    from scn.envs.jax_envs import register_all

    register_all()


FAMILIES: list[EnvFamily] = [
    # before "driving": scn/AtlasForwardWalkBulletEnv-v0 is ours too, but a PyBullet env
    EnvFamily("pybullet", lambda i: i.endswith("BulletEnv-v0"), module="pybullet_envs_gymnasium",
              extra="roboschool", register=lambda: _pybullet().register()),
    EnvFamily("mujoco", lambda i: i.split("-v")[0] in _MUJOCO_NAMES, module="mujoco",
              extra="mujoco", setup=_quiet_mujoco),
    EnvFamily("driving", lambda i: i.startswith("scn/"), register=_register_driving),
    EnvFamily("ale", lambda i: i.startswith("ALE/"), module="ale_py", extra="atari",
              register=_register_ale),
    # the paper's Atari protocol: Baselines' NoFrameskip-v4 games with DeepMind's preprocessing
    EnvFamily("atari", lambda i: i.endswith("NoFrameskip-v4"), module="ale_py", extra="atari",
              register=_register_ale, check=_check_atari, wrap=_wrap_atari),
]


def register_family(family: EnvFamily) -> EnvFamily:
    """Add a family, or replace the one of the same name; it is matched before the built-ins."""
    FAMILIES[:] = [family, *(f for f in FAMILIES if f.name != family.name)]
    return family


def family_of(env_id: str) -> EnvFamily | None:
    """The family an env id belongs to (None: a plain Gymnasium id)."""
    base = base_env_id(env_id)
    return next((f for f in FAMILIES if f.matches(base)), None)


def family_name(env_id: str) -> str | None:
    """The name of the family an env id belongs to (None: a plain Gymnasium id): the one answer
    to "is this an Atari game?" (``family_name(env_id) == "atari"``), keyword arguments aside,
    for the vector envs, the trainers' per-family settings, rendering and the report."""
    family = family_of(env_id)
    return None if family is None else family.name


def check_env_id(env_id: str) -> EnvFamily | None:
    """Raise a ScnError for an unknown env id (naming the closest known ids) or one whose
    simulator is not installed (naming the extra); returns its family. Keyword arguments are
    checked when the env is made (``make_env``)."""
    env_id = split_env_id(env_id)[0]
    if env_id in RETIRED_IDS:
        raise ScnError(f"{env_id} is retired (its episodes changed): use {RETIRED_IDS[env_id]}")
    family = family_of(env_id)
    if family is not None:
        family.prepare(env_id)
        if family.check is not None:
            family.check(env_id)
    if env_id in gym.registry:
        return family
    close = difflib.get_close_matches(env_id, list(gym.registry), n=4, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else \
        "; see gymnasium.pprint_registry() for the registered ids"
    raise ScnError(f"unknown env id {env_id!r}{hint}")


def make_env(env_id: str, **kwargs) -> gym.Env:
    """``gymnasium.make`` with the family's setup and wrappers, and one-line errors; the id's own
    keyword arguments are passed on, and ``kwargs`` beside them (e.g. ``render_mode``)."""
    family = check_env_id(env_id)
    if family is not None and family.setup is not None:
        family.setup()
    base, own = split_env_id(env_id)
    try:
        env = gym.make(base, **own, **kwargs)
    except gym.error.DependencyNotInstalled as e:
        extra = family.extra if family is not None and family.extra else "dev"
        raise ScnError(f"{env_id} needs an optional dependency that is not installed ({e}): "
                       f"pip install 'scn[{extra}]'") from e
    except Exception as e:  # the plain id is known: the arguments are what failed
        if not own or isinstance(e, ScnError):
            raise
        raise ScnError(f"{base} cannot be made with the keyword arguments of {env_id!r} "
                       f"({type(e).__name__}: {e})") from e
    if family is not None and family.wrap is not None:
        env = family.wrap(env)
    return env


def env_spaces(env_id: str) -> tuple[gym.Space, gym.Space]:
    """(observation_space, action_space) of an env id."""
    env = make_env(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()
