"""Environments: Gymnasium ids behind one ``make_env``; our JAX-native driving envs come later."""

from scn.envs.make import check_env_id, env_spaces, make_env

__all__ = ["check_env_id", "env_spaces", "make_env"]
