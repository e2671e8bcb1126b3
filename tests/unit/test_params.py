"""Exact parameter counts, flat vectors, and save / load round trips."""

import itertools

import jax
import numpy as np
import pytest

from scn.errors import ScnError
from scn.policies import (
    ActionSpace,
    count_params,
    load_policy,
    make_policy,
    ravel,
    read_policy_file,
    save_policy,
)
from scn.running_stats import RunningMeanStd


def mlp_count(o, hidden, a, out_bias=True):
    dims = [o, *hidden]
    n = sum(i * j + j for i, j in itertools.pairwise(dims))
    return n + dims[-1] * a + (a if out_bias else 0)


def hand_count(spec, algo, o, a):
    """Counts written out from the architecture definitions (docs/architecture.md, README's
    policy table)."""
    linear = o * a + a
    two = algo != "es"
    return {
        "mlp-64": mlp_count(o, (64, 64), a),
        "mlp-16": mlp_count(o, (16, 16), a),
        "scn-16": mlp_count(o, (16, 16) if two else (16,), a, out_bias=False) + linear,
        "scn-32x32": mlp_count(o, (32, 32), a, out_bias=False) + linear,
        "linear": linear,
        "loco-16": 3 * 16 * a + linear,
    }[spec]


@pytest.mark.parametrize("obs_act", [(17, 6), (11, 3), (376, 17), (8, 2), (1, 1)])
@pytest.mark.parametrize("spec", ["mlp-64", "mlp-16", "scn-16", "scn-32x32", "linear", "loco-16"])
@pytest.mark.parametrize("algo", ["es", "ppo"])
def test_counts_match_hand_computed(obs_act, spec, algo):
    o, a = obs_act
    n = count_params(make_policy(spec, algo, (o,), ActionSpace.box(a)))
    assert n.network == hand_count(spec, algo, o, a)
    assert n.log_std == (a if algo == "ppo" else 0)


def test_concrete_values():
    # HalfCheetah (17 obs, 6 actions): 17*16+16 + 16*16+16 + 16*6 + 17*6+6 = 764
    assert count_params(make_policy("scn-16", "ppo", (17,), ActionSpace.box(6))).network == 764
    assert count_params(make_policy("mlp-64", "ppo", (17,), ActionSpace.box(6))).network == 5702
    assert count_params(make_policy("scn-16", "es", (17,), ActionSpace.box(6))).network == 492


def test_paper_es_size_ratio_is_reproduced():
    """Paper: 'for ES, SCN-16 is only 15.6% of the size of MLP-64 averaged across 6 MuJoCo envs'.

    MuJoCo v1 (obs, act): HalfCheetah, Hopper, Humanoid, Walker2d, Swimmer, Ant.
    """
    envs = [(17, 6), (11, 3), (376, 17), (17, 6), (8, 2), (111, 8)]
    ratios = [
        count_params(make_policy("scn-16", "es", (o,), ActionSpace.box(a))).total
        / count_params(make_policy("mlp-64", "es", (o,), ActionSpace.box(a))).total
        for o, a in envs
    ]
    assert round(100 * float(np.mean(ratios)), 1) == 15.6


def test_cnn_counts():
    conv = (8 * 8 * 4 * 32 + 32) + (4 * 4 * 32 * 64 + 64) + (3 * 3 * 64 * 64 + 64)
    feat = 7 * 7 * 64
    discrete = ActionSpace("discrete", 6)
    scn8 = count_params(make_policy("cnn-scn-8", "ppo", (4, 84, 84), discrete))
    assert scn8.network == conv + (feat * 8 + 8 + 8 * 6) + (feat * 6 + 6)
    mlp512 = count_params(make_policy("cnn-mlp-512", "ppo", (84, 84, 4), discrete))
    assert mlp512.network == conv + feat * 512 + 512 + 512 * 6 + 6
    assert scn8.log_std == mlp512.log_std == 0


def test_ravel_round_trip():
    policy = make_policy("scn-16", "es", (5,), ActionSpace.box(2))
    params = policy.init(jax.random.key(0))
    flat, unravel = ravel(params)
    assert flat.shape == (count_params(policy).total,)
    rebuilt = unravel(flat + 1.0)
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(rebuilt), strict=True):
        np.testing.assert_allclose(np.asarray(a) + 1.0, b, rtol=1e-6)


@pytest.mark.parametrize(("spec", "algo"), [("scn-16", "ppo"), ("loco-16", "es"), ("linear", "es"),
                                            ("mlp-64", "acktr")])
def test_save_load_round_trip(tmp_path, spec, algo):
    policy = make_policy(spec, algo, (7,), ActionSpace("box", 3, (-1.0,) * 3, (2.0,) * 3))
    params = jax.tree.map(lambda x: x + 0.5, policy.init(jax.random.key(1)))
    norm = RunningMeanStd.zeros((7,)).update(np.random.default_rng(0).normal(2.0, 3.0, (50, 7)))
    path = tmp_path / "sub" / "policy.scn"
    save_policy(path, policy, params, norm, obs_clip=5.0, metadata={"env": "X-v0"})
    loaded = load_policy(path)
    assert loaded.policy == policy
    assert loaded.obs_clip == 5.0
    np.testing.assert_allclose(loaded.obs_norm.mean, norm.mean)
    np.testing.assert_allclose(loaded.obs_norm.var, norm.var)
    assert loaded.obs_norm.count == norm.count
    for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(loaded.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), b)
    obs = np.random.default_rng(1).normal(2.0, 3.0, (4, 7))
    t = np.linspace(0, 1, 4)
    expected = policy.act(params, norm.normalize(obs, 5.0).astype(np.float32), t)
    np.testing.assert_allclose(loaded.act(obs, t), np.asarray(expected), rtol=1e-5, atol=1e-6)
    assert read_policy_file(path)[3]["metadata"] == {"env": "X-v0"}
    assert [p.name for p in path.parent.iterdir()] == ["policy.scn"]  # no temp file left


def test_save_load_without_normaliser(tmp_path):
    policy = make_policy("scn-8", "ppo", (3,), ActionSpace("discrete", 4))
    params = policy.init(jax.random.key(2))
    save_policy(tmp_path / "p.scn", policy, params)
    loaded = load_policy(tmp_path / "p.scn")
    assert loaded.obs_norm is None
    obs = np.ones((2, 3), np.float32)
    np.testing.assert_array_equal(loaded.act(obs), np.asarray(policy.act(params, obs)))


def test_bad_policy_files(tmp_path):
    policy = make_policy("scn-16", "ppo", (3,), ActionSpace.box(1))
    good = tmp_path / "good.scn"
    save_policy(good, policy, policy.init(jax.random.key(0)))
    truncated = tmp_path / "truncated.scn"
    truncated.write_bytes(good.read_bytes()[:-40])
    foreign = tmp_path / "foreign.scn"
    foreign.write_text("hello")
    for path in (truncated, foreign):
        with pytest.raises(ScnError, match="not a valid scn policy file"):
            load_policy(path)
    with pytest.raises(ScnError, match="does not exist"):
        load_policy(tmp_path / "missing.scn")


def test_policy_file_checksum(tmp_path):
    """A flipped byte is refused; files written before the checksum still load."""
    from flax import serialization

    policy = make_policy("scn-16", "ppo", (3,), ActionSpace.box(1))
    params = policy.init(jax.random.key(0))
    good = tmp_path / "good.scn"
    save_policy(good, policy, params, RunningMeanStd.zeros((3,)))
    data = bytearray(good.read_bytes())
    data[len(data) // 2] ^= 0x01
    flipped = tmp_path / "flipped.scn"
    flipped.write_bytes(bytes(data))
    with pytest.raises(ScnError, match=r"flipped.scn is corrupt \(its sha256 does not match"):
        load_policy(flipped)
    doc = serialization.msgpack_restore(good.read_bytes())
    del doc["sha256"]
    old = tmp_path / "old.scn"
    old.write_bytes(serialization.msgpack_serialize(doc))
    for a, b in zip(jax.tree.leaves(read_policy_file(old)[1]), jax.tree.leaves(params),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    assert "sha256" not in read_policy_file(good)[3]
