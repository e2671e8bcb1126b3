"""Environments: Gymnasium ids behind one ``make_env`` (env families), host vector envs, and our
JAX-native driving envs.

Importing this package registers the JAX-native ids (``scn/UnprotectedLeftTurn-v1``,
``scn/Merge-v1``) with Gymnasium, so ``gymnasium.make`` and ``gymnasium.make_vec`` know them.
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

register_all()

__all__ = ["FAMILIES", "EnvFamily", "check_env_id", "env_spaces", "family_name", "family_of",
           "is_jax_env", "jax_env_ids", "make_env", "make_jax_env", "register_family"]
