"""The XLA collectors (PPO and ES with backend jax) and the Gymnasium faces of
JAX-native envs, on a tiny functional env (conftest.py)."""

import json
from dataclasses import replace

import gymnasium as gym
import jax
import numpy as np
import pytest

from scn.errors import ScnError
from scn.policies import ravel
from scn.trainers import RunSpec, train
from scn.trainers.es import ESConfig, make_evaluator
from scn.trainers.evaluators import Task
from scn.trainers.ppo import PPOConfig

ENV = "scn-test/PointMass-v0"


@pytest.fixture(autouse=True)
def _point_mass_registered(point_mass):
    """The tests here use the point-mass env of conftest.py."""
CFG = PPOConfig(num_envs=8, num_steps=32, num_minibatches=4, update_epochs=2)


def test_gymnasium_faces():
    env = gym.make(ENV)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (3,) and env.action_space.shape == (1,)
    _, reward, terminated, truncated, info = env.step(np.array([0.5], np.float32))
    assert isinstance(reward, float) and not terminated and not truncated and "goal" in info
    with pytest.raises(ScnError, match="not finite"):
        env.step(np.array([np.nan], np.float32))
    vec = gym.make_vec(ENV, num_envs=4, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4, 3)
    for _ in range(60):  # past the 50-step limit: every env has reset itself once
        obs, rewards, terminated, truncated, _ = vec.step(np.zeros((4, 1), np.float32))
    assert obs.shape == (4, 3) and rewards.shape == (4,)
    with pytest.raises(ScnError, match="NaN"):
        vec.step(np.full((4, 1), np.nan, np.float32))


def test_vector_env_reports_the_final_observation_of_finished_episodes():
    vec = gym.make_vec(ENV, num_envs=4, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=1)
    checked = 0
    for _ in range(50):  # the toy env's obs[2] is t / 50: its 50th step truncates
        prev = obs
        obs, _, terminated, truncated, infos = vec.step(np.zeros((4, 1), np.float32))
        done = terminated | truncated
        if not done.any():
            assert "final_obs" not in infos
            continue
        np.testing.assert_array_equal(infos["_final_obs"], done)
        for i in range(4):
            final = infos["final_obs"][i]
            if not done[i]:
                assert final is None
                continue
            assert final[2] == pytest.approx(prev[i][2] + 1 / 50) and obs[i][2] == 0.0
            assert abs(final[0] - prev[i][0]) < 0.05  # one step on from the previous obs
            checked += 1
    assert checked >= 4  # every env finished at least once (goal or the 50-step limit)


def test_ppo_jax_backend_runs_and_is_deterministic(tmp_path):
    run = RunSpec(ENV, "scn-16", 1, 4 * CFG.batch_size, "jax", checkpoint_every=1)
    a = train(run, CFG, str(tmp_path / "a"))
    b = train(run, CFG, str(tmp_path / "b"))
    assert a.timesteps == 4 * CFG.batch_size and a.episodes > 0
    assert a == replace(b, wall_time_s=a.wall_time_s, steps_per_second=a.steps_per_second)
    assert (tmp_path / "a/episodes.csv").read_text() == (tmp_path / "b/episodes.csv").read_text()
    rows = (tmp_path / "a/episodes.csv").read_text().splitlines()[1:]
    assert all(int(r.split(",")[2]) <= 50 for r in rows)  # lengths within the time limit


def test_ppo_jax_backend_resumes_exactly(tmp_path):
    run = RunSpec(ENV, "mlp-64", 2, 6 * CFG.batch_size, "jax", checkpoint_every=2)
    full = train(run, CFG, str(tmp_path / "full"))

    def crash(info):
        if info.timesteps >= 3 * CFG.batch_size:  # one iteration past the 2nd checkpoint
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(run, CFG, str(tmp_path / "cut"), progress=crash)
    assert not (tmp_path / "cut/summary.json").exists()
    resumed = train(run, CFG, str(tmp_path / "cut"), resume=True)
    for k in ("timesteps", "episodes", "final_reward", "average_episodic_reward"):
        assert getattr(resumed, k) == getattr(full, k)
    assert (tmp_path / "cut/episodes.csv").read_text() == \
        (tmp_path / "full/episodes.csv").read_text()
    assert (tmp_path / "cut/policy.scn").read_bytes() == (tmp_path / "full/policy.scn").read_bytes()


@pytest.mark.parametrize("backend", ["jax", "gymnasium"])
def test_ppo_obs_variance_floor_reaches_the_rollout_and_the_policy_file(tmp_path, backend):
    """obs_min_var: two of the point mass's three features have variances below 0.2, so a floor
    of 1 changes their normalised values, hence the actions and episodes; the policy file keeps
    it for evaluation."""
    from scn.policies.params import load_policy

    run = RunSpec(ENV, "scn-16", 1, 2 * CFG.batch_size, backend)
    train(run, CFG, str(tmp_path / "plain"))
    train(run, replace(CFG, obs_min_var=1.0), str(tmp_path / "floor"))
    episodes = [(tmp_path / d / "episodes.csv").read_text() for d in ("plain", "floor")]
    assert episodes[0] != episodes[1]
    assert load_policy(tmp_path / "plain/policy.scn").obs_min_var is None
    policy = load_policy(tmp_path / "floor/policy.scn")
    assert policy.obs_min_var == 1.0 and (np.asarray(policy.obs_norm.var) < 0.2).sum() == 2
    with pytest.raises(ScnError, match=r"PPOConfig\.obs_min_var"):
        PPOConfig(obs_min_var=-1.0)


def test_ppo_jax_backend_learns_point_mass(tmp_path):
    s = train(RunSpec(ENV, "scn-16", 1, 100_000, "jax"),
              PPOConfig(num_envs=16, num_steps=128, num_minibatches=4, update_epochs=4),
                  str(tmp_path / "run"))
    # a random policy scores about -50 (|x| ~ 1 for 50 steps); reaching the origin scores > -10
    rets = [float(r.split(",")[1]) for r in
            (tmp_path / "run/episodes.csv").read_text().splitlines()[1:]]
    print(np.mean(rets[:100]), s.final_reward)
    assert np.mean(rets[:100]) < -35 and s.final_reward > -20


def test_jax_backend_needs_a_jax_env(tmp_path):
    with pytest.raises(ScnError, match="JAX-native"):
        train(RunSpec("InvertedPendulum-v5", "scn-16", 1, 1000, "jax"), CFG,
              str(tmp_path / "x"))
    with pytest.raises(ScnError, match="JAX-native"):
        make_evaluator(RunSpec("InvertedPendulum-v5", "scn-16", 1, 1000, "jax"), ESConfig())
    assert not (tmp_path / "x").exists()


def test_es_jax_evaluator_matches_serial():
    results = {}
    for name in ("serial", "jax"):
        backend = "jax" if name == "jax" else "gymnasium"
        ev = make_evaluator(RunSpec(ENV, "scn-16", 1, 1000, backend), ESConfig(population=8))
        policy = ev.runner.policy if name == "serial" else ev.policy
        theta = np.asarray(ravel(policy.init(jax.random.key(0)))[0], np.float32)
        record = np.array([1, 0, 0, 1, 0, 0, 0, 1], bool)
        task = Task(theta, 0.1, np.arange(4) + 10, np.arange(4) + 100, record, np.zeros(3),
                    np.ones(3), 5.0)
        results[name] = ev.evaluate(task)
        ev.close()
    s, j = results["serial"], results["jax"]
    np.testing.assert_array_equal(s.lengths, j.lengths)
    np.testing.assert_array_equal(s.obs_count, j.obs_count)
    np.testing.assert_allclose(s.returns, j.returns, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(s.obs_sum, j.obs_sum, rtol=1e-4, atol=1e-3)
    assert json.dumps(s.lengths.tolist())  # results are plain numpy
