"""``scn eval --stochastic``: actions drawn from the policy's distribution instead of its mean."""

from __future__ import annotations

import json

import gymnasium as gym
import jax
import numpy as np
import pytest

from scn.cli import main
from scn.errors import ScnError
from scn.policies import InferencePolicy, make_policy
from scn.trainers.rollout import play_episodes

BOX = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


def _inference(algo: str, action_space=BOX, log_std: float | None = None) -> InferencePolicy:
    policy = make_policy("scn-16", algo, (5,), action_space)
    params = policy.init(jax.random.key(0))
    if log_std is not None:
        params["params"]["log_std"] = np.full(2, log_std, np.float32)
    return InferencePolicy(policy, params)


def test_gaussian_samples_have_the_mean_and_the_learned_std():
    pol = _inference("ppo", log_std=np.log(0.3))
    obs = np.tile(np.linspace(-1, 1, 5, dtype=np.float32), (20000, 1))
    draws = pol.sample(obs, np.random.default_rng(0))
    assert draws.shape == (20000, 2) and draws.dtype == np.float32
    np.testing.assert_allclose(draws.mean(0), pol.raw(obs[0]), atol=0.01)
    np.testing.assert_allclose(draws.std(0), 0.3, rtol=0.03)
    one = pol.sample(obs[0], np.random.default_rng(1))
    assert one.shape == (2,)


def test_categorical_samples_follow_the_softmax():
    pol = _inference("ppo", gym.spaces.Discrete(3))
    obs = np.tile(np.linspace(-3, 3, 5, dtype=np.float32), (30000, 1))
    logits = pol.raw(obs[0]).astype(np.float64)
    p = np.exp(logits - logits.max())
    p /= p.sum()
    draws = pol.sample(obs, np.random.default_rng(0))
    np.testing.assert_allclose(np.bincount(draws, minlength=3) / len(draws), p, atol=0.01)


def test_es_policies_are_refused():
    env = gym.make("Pendulum-v1")
    policy = make_policy("scn-16", "es", env.observation_space, env.action_space)
    pol = InferencePolicy(policy, policy.init(jax.random.key(0)))
    with pytest.raises(ScnError, match="deterministic"):
        play_episodes(pol, env, episodes=1, stochastic=True)
    with pytest.raises(ScnError, match="no action distribution"):
        pol.sample(np.zeros(3, np.float32), np.random.default_rng(0))


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("stoch") / "run"
    main(["train", "--env", "Pendulum-v1", "--total-timesteps", "512", "--seed", "0",
          "--no-progress", "--ppo.num-steps", "256", "--ppo.num-minibatches", "4",
          "--ppo.update-epochs", "1", "--out", str(out)])
    return out


def _eval(run, capsys, *flags: str) -> dict:
    main(["eval", str(run), "--episodes", "2", "--json", *flags])
    return json.loads(capsys.readouterr().out)


def test_cli_stochastic_samples_and_is_reproducible(ppo_run, capsys):
    det = _eval(ppo_run, capsys)
    sto = _eval(ppo_run, capsys, "--stochastic", "--seed", "3")
    again = _eval(ppo_run, capsys, "--stochastic", "--seed", "3")
    assert det["stochastic"] is False and sto["stochastic"] is True
    assert sto["returns"] == again["returns"]
    # a freshly trained PPO policy has std ~1 on Pendulum: sampled episodes differ from the mean's
    assert not np.allclose(sto["returns"], _eval(ppo_run, capsys, "--seed", "3")["returns"])
