"""Env ids with Gymnasium keyword arguments (``Ant-v5@KEY=VALUE``): parsing, the one canonical
spelling, and the env each maker builds from them."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from scn.envs import env_spaces, family_name, family_of, is_jax_env, make_env, make_jax_env
from scn.envs.atari import game_of
from scn.envs.ids import base_env_id, canonical_env_id, split_env_id
from scn.envs.vector import make_host_envs
from scn.errors import ScnError
from scn.experiments.sweep.grid import Cell
from scn.trainers.base import RunSpec

HOPPER_XPOS = "Hopper-v5@exclude_current_positions_from_observation=False"


def test_values_are_literals_json_words_or_bare_strings():
    base, kwargs = split_env_id("Ant-v5@a=False, b=true,c=0.5,d=(-1.0, 1.0),e=ant.xml,f='True'")
    assert base == "Ant-v5"
    assert kwargs == {"a": False, "b": True, "c": 0.5, "d": (-1.0, 1.0), "e": "ant.xml",
                      "f": "True"}
    assert split_env_id("Ant-v5") == ("Ant-v5", {})
    assert base_env_id("ALE/Pong-v5@frameskip=1") == "ALE/Pong-v5"


def test_one_spelling_per_variant():
    assert canonical_env_id("Ant-v5@z=1,a=false,r=(-1.0, 1.0)") == \
        "Ant-v5@a=False,r=(-1.0,1.0),z=1"
    assert canonical_env_id("Ant-v5") == "Ant-v5"
    assert canonical_env_id("X-v0@s='a,b',t=True") == "X-v0@s='a,b',t=True"


@pytest.mark.parametrize(("text", "match"), [
    ("@a=1", "names no env"),
    ("Ant-v5@", "bad keyword argument"),
    ("Ant-v5@a", "bad keyword argument 'a'"),
    ("Ant-v5@1a=2", "bad keyword argument"),
    ("Ant-v5@a=", "bad keyword argument"),
    ("Ant-v5@a=1,a=2", "'a' given twice"),
])
def test_malformed_arguments_are_refused(text, match):
    with pytest.raises(ScnError, match=match):
        split_env_id(text)


values = st.one_of(st.booleans(), st.none(), st.integers(-10**6, 10**6),
                   st.floats(allow_nan=False, allow_infinity=False),
                   st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
                   st.text("abcxyz_./-", min_size=1, max_size=8))


@given(st.dictionaries(st.from_regex(r"[a-z_][a-z0-9_]{0,10}", fullmatch=True), values,
                       min_size=1, max_size=4))
def test_canonical_ids_read_back_as_the_same_arguments(kwargs):
    env_id = canonical_env_id("Env-v0@" + ",".join(f"{k}={v!r}" for k, v in kwargs.items()))
    assert split_env_id(env_id) == ("Env-v0", kwargs)
    assert canonical_env_id(env_id) == env_id
    assert " " not in env_id.partition("@")[0]


def test_run_specs_and_cells_store_the_canonical_spelling():
    spelled = "Hopper-v5@exclude_current_positions_from_observation=false"
    assert RunSpec(spelled, "scn-16", 1, 100).env_id == HOPPER_XPOS
    cell = Cell("ppo", spelled, "scn-16", 1, 100)
    assert cell.env_id == HOPPER_XPOS
    assert cell.run_dir == f"{HOPPER_XPOS}/ppo/scn-16/seed-1"
    assert cell.expected_config()["env_id"] == HOPPER_XPOS


def test_the_env_gets_the_arguments_and_its_family_the_plain_id():
    assert family_of(HOPPER_XPOS).name == "mujoco"
    assert env_spaces("Hopper-v5")[0].shape == (11,)
    assert env_spaces(HOPPER_XPOS)[0].shape == (12,)  # x position kept
    env = make_env("Pendulum-v1@g=2.0")
    assert env.unwrapped.g == 2.0
    env.close()
    envs = make_host_envs(HOPPER_XPOS, 2, seed=0)
    assert envs.reset().shape == (2, 12)
    envs.close()
    sticky = "PongNoFrameskip-v4@repeat_action_probability=0.25"
    assert family_name(sticky) == "atari" and game_of(sticky) == "pong"


def test_an_argument_the_env_does_not_take_or_fails_on_is_one_clear_error():
    with pytest.raises(ScnError, match=r"Hopper-v5 cannot be made with the keyword arguments of "
                                       r"'Hopper-v5@no_such=1' \(TypeError: .*no_such"):
        make_env("Hopper-v5@no_such=1")
    with pytest.raises(ScnError, match=r"'Hopper-v5@frame_skip=0' \(ZeroDivisionError"):
        make_env("Hopper-v5@frame_skip=0")  # a value the env fails on
    with pytest.raises(ScnError, match="unknown env id 'Hoper-v5'"):
        make_env("Hoper-v5@a=1")


def test_envpool_refuses_arguments():
    pytest.importorskip("envpool")
    with pytest.raises(ScnError, match="envpool takes no Gymnasium keyword arguments"):
        make_host_envs(HOPPER_XPOS, 2, seed=0, backend="envpool")


def test_a_driving_variant_is_the_same_scenario_with_other_parameters():
    variant = "scn/Merge-v1@observed_agents=2"
    assert is_jax_env(variant) and family_of(variant).name == "driving"
    assert make_jax_env("scn/Merge-v1").obs_size == 52
    assert make_jax_env(variant).obs_size == 24  # two observed cars instead of six
    assert make_env(variant).observation_space.shape == (24,)
    with pytest.raises(ScnError, match="unknown merge parameter"):
        make_jax_env("scn/Merge-v1@no_such=1")


def test_comma_lists_keep_an_env_ids_arguments_together():
    from scn.cli import _split_list

    assert _split_list(("Hopper-v5,Ant-v5@a=1, b=(0,1),Swimmer-v5", "mujoco")) == [
        "Hopper-v5", "Ant-v5@a=1, b=(0,1)", "Swimmer-v5", "mujoco"]
    assert _split_list(("1,2", "3")) == ["1", "2", "3"]
