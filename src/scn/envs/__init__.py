"""Environments: Gymnasium ids behind one ``make_env`` (env families), host vector envs, and our
JAX-native driving envs.

Importing this package registers every id of ours with Gymnasium, so ``gymnasium.make`` and
``gymnasium.make_vec`` know them: the JAX-native driving ids (``scn/UnprotectedLeftTurn-v1``,
``scn/Merge-v1``), ``scn/AtlasForwardWalkBulletEnv-v0`` and the five Roboschool walkers of
``pybullet-envs-gymnasium`` (``HopperBulletEnv-v0``, ...), built by our batched envs. The entry
points are strings: PyBullet is imported only when such an env is made. The Atari ids are
ale-py's (``gymnasium.register_envs(ale_py)``); ``make_env`` adds the paper's preprocessing.
"""

from scn.envs.jax_envs import is_jax_env, jax_env_ids, make_jax_env, register_all
from scn.envs.make import (
    FAMILIES,
    EnvFamily,
    check_env_id,
    env_spaces,
    family_name,
    family_of,
    make_env,
    register_family,
)
from scn.envs.pybullet import register as _pybullet_register

register_all()
_pybullet_register()

__all__ = ["FAMILIES", "EnvFamily", "check_env_id", "env_spaces", "family_name", "family_of",
           "is_jax_env", "jax_env_ids", "make_env", "make_jax_env", "register_family"]
