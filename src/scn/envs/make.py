"""One place that turns an env id into a Gymnasium env, with clear errors.

Unknown ids get the closest registered ids; ids whose simulator is an optional dependency (MuJoCo,
ALE) get the pip extra to install.
"""

from __future__ import annotations

import difflib
import warnings

import gymnasium as gym

from scn.errors import ScnError, require

# Env-id prefixes / names whose simulator comes from an optional extra: (module, extra).
_OPTIONAL = {
    "ALE/": ("ale_py", "atari"),
}
_MUJOCO_NAMES = ("Ant", "HalfCheetah", "Hopper", "Humanoid", "HumanoidStandup", "InvertedPendulum",
                 "InvertedDoublePendulum", "Pusher", "Reacher", "Swimmer", "Walker2d")


def _register_optional(env_id: str) -> None:
    if env_id.startswith("ALE/"):
        require("ale_py", "atari", env_id)
        import ale_py

        gym.register_envs(ale_py)


def _needed_extra(env_id: str) -> tuple[str, str] | None:
    for prefix, need in _OPTIONAL.items():
        if env_id.startswith(prefix):
            return need
    if env_id.split("-v")[0] in _MUJOCO_NAMES:
        return ("mujoco", "mujoco")
    return None


def check_env_id(env_id: str) -> None:
    """Raise a ScnError for an unknown env id, naming the closest known ids."""
    _register_optional(env_id)
    if env_id in gym.registry:
        return
    close = difflib.get_close_matches(env_id, list(gym.registry), n=4, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else \
        "; see gymnasium.pprint_registry() for the registered ids"
    raise ScnError(f"unknown env id {env_id!r}{hint}")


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


def make_env(env_id: str, **kwargs) -> gym.Env:
    """``gymnasium.make`` with clear one-line errors for unknown ids and missing extras."""
    check_env_id(env_id)
    need = _needed_extra(env_id)
    if need is not None:
        require(*need, env_id)
        if need[0] == "mujoco":
            _quiet_mujoco()
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.DependencyNotInstalled as e:
        extra = need[1] if need else "dev"
        raise ScnError(f"{env_id} needs an optional dependency that is not installed ({e}): "
                       f"pip install 'scn[{extra}]'") from e


def env_spaces(env_id: str) -> tuple[gym.Space, gym.Space]:
    """(observation_space, action_space) of an env id."""
    env = make_env(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()
