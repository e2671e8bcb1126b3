"""Host env backends: replayed state equals the original; envpool matches Gymnasium's v5 tasks."""

import numpy as np
import pytest

from scn.envs import make_env
from scn.envs.vector import GymnasiumEnvs, make_host_envs
from scn.errors import ScnError


def drive(envs, actions):
    out = []
    for a in actions:
        obs, rew, done, eps = envs.step(a)
        out.append((obs.copy(), rew.copy(), done.copy(), [(e.env_index, e.ret, e.length)
                                                         for e in eps]))
    return out


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Pendulum-v1"])
def test_state_dict_replay_continues_bit_for_bit(env_id):
    rng = np.random.default_rng(0)
    a = GymnasiumEnvs(env_id, 2, seed=5)
    a.reset()
    dim = a.action_space.shape[0]
    drive(a, rng.uniform(-1, 1, (150, 2, dim)))  # Hopper episodes end within this
    state = a.state_dict()
    future = rng.uniform(-1, 1, (300, 2, dim))
    expected = drive(a, future)
    b = GymnasiumEnvs(env_id, 2, seed=999)  # other seed: everything comes from the state
    b.reset()
    b.load_state_dict(state)
    got = drive(b, future)
    for (o1, r1, d1, e1), (o2, r2, d2, e2) in zip(expected, got, strict=True):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        assert e1 == e2


def test_autoreset_reports_episodes():
    envs = make_host_envs("CartPole-v1", 3, seed=0)
    envs.reset()
    lengths = []
    for _ in range(200):
        _, _, done, eps = envs.step(np.zeros(3, np.int64))
        assert len(eps) == done.sum()
        lengths += [e.length for e in eps]
    assert lengths and all(8 <= n <= 30 for n in lengths)  # always pushing left falls fast
    assert np.all(envs.episode_time() < 30 * envs.dt)


def test_bad_backend_and_env_count():
    with pytest.raises(ScnError, match="unknown backend"):
        make_host_envs("Pendulum-v1", 1, 0, backend="brax")
    with pytest.raises(ScnError, match="at least 1"):
        make_host_envs("Pendulum-v1", 0, 0)


# envpool's v5 tasks against Gymnasium's: start Gymnasium from envpool's initial state, apply the
# same actions, compare observations and rewards.
# Ant-v5 and Humanoid-v5 differ; docs/benchmarks.md says where.
QPOS_SKIP = {"HalfCheetah-v5": 1, "Hopper-v5": 1, "Walker2d-v5": 1, "Swimmer-v5": 2}


@pytest.mark.parametrize("env_id", sorted(QPOS_SKIP))
def test_envpool_matches_gymnasium(env_id):
    envpool = pytest.importorskip("envpool")
    pool = envpool.make_gymnasium(env_id, num_envs=1, seed=3)
    obs_pool = pool.reset()[0][0]
    env = make_env(env_id)
    env.reset(seed=0)
    model = env.unwrapped
    nq = model.model.nq - QPOS_SKIP[env_id]
    qpos = np.concatenate([np.zeros(QPOS_SKIP[env_id]), obs_pool[:nq]])
    model.set_state(qpos, obs_pool[nq:])
    rng = np.random.default_rng(0)
    for t in range(50):
        action = rng.uniform(-1, 1, env.action_space.shape)
        obs_gym, r_gym, term_gym, _, _ = env.step(action)
        obs_p, r_p, term_p, _, _ = pool.step(action[None])
        np.testing.assert_allclose(obs_p[0], obs_gym, rtol=1e-4, atol=1e-4, err_msg=f"step {t}")
        assert r_p[0] == pytest.approx(r_gym, rel=1e-4, abs=1e-4), t
        assert bool(term_p[0]) == term_gym
        if term_gym:
            break
