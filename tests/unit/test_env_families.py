"""Env families: how an id is matched, the extra its simulator needs, registration, wrappers."""

import gymnasium as gym
import pytest

from scn.envs import EnvFamily, family_name, family_of, make_env, register_family
from scn.envs.make import FAMILIES
from scn.errors import ScnError


def test_builtin_families():
    assert family_of("HalfCheetah-v5").name == "mujoco"
    assert family_of("scn/Merge-v1").name == "driving"
    assert family_of("ALE/Pong-v5").name == "ale"
    assert family_of("CartPole-v1") is None
    # "is this an Atari game?" has one answer, the family's, keyword arguments aside
    assert family_name("BreakoutNoFrameskip-v4@repeat_action_probability=0.25") == "atari"
    assert family_name("ALE/Breakout-v5") == "ale" and family_name("CartPole-v1") is None


@pytest.fixture
def restore_families():
    saved = list(FAMILIES)
    yield
    FAMILIES[:] = saved


def test_a_new_family_registers_its_ids_and_wraps_every_env(restore_families):
    registered = []

    def register():
        if "Fam/Pendulum-v0" not in gym.registry:
            gym.register("Fam/Pendulum-v0", max_episode_steps=7,
                         entry_point="gymnasium.envs.classic_control:PendulumEnv")
        registered.append(True)

    register_family(EnvFamily("fam", lambda i: i.startswith("Fam/"), register=register,
                              wrap=gym.wrappers.ClipAction))
    env = make_env("Fam/Pendulum-v0")
    assert registered and isinstance(env, gym.wrappers.ClipAction)
    env.close()


def test_missing_simulator_names_the_extra(restore_families):
    register_family(EnvFamily("absent", lambda i: i.startswith("Absent/"),
                              module="scn_no_such_module", extra="absent"))
    with pytest.raises(ScnError, match=r"pip install 'scn\[absent\]'"):
        make_env("Absent/Thing-v0")


def test_unknown_id_suggests_close_ones():
    with pytest.raises(ScnError, match="did you mean Hopper-v5"):
        make_env("Hoper-v5")


@pytest.mark.parametrize("old", ["scn/UnprotectedLeftTurn-v0", "scn/Merge-v0"])
def test_retired_driving_ids_name_their_replacement(old):
    new = old.replace("-v0", "-v1")
    with pytest.raises(ScnError, match=f"{old} is retired .*: use {new}$"):
        make_env(old)
    assert make_env(new).observation_space.shape == (52,)
