"""The PPO host rollout records what the policy did: actions from the stored observations and
times, the env's copy clipped, episode times, for every head and forward (packed, categorical,
JAX CNN)."""

import gymnasium as gym
import jax
import numpy as np
import pytest

from scn.envs.vector import make_host_envs
from scn.policies import make_policy
from scn.trainers.ppo import HostAgent, PPOConfig, collect


class TinyImages(gym.Env):
    """Random 4x36x36 uint8 frames, 3 actions, episodes of 7 steps."""

    observation_space = gym.spaces.Box(0, 255, (4, 36, 36), np.uint8)
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.integers(0, 256, (4, 36, 36), dtype=np.uint8), {}

    def step(self, action):
        assert self.action_space.contains(action)
        self.t += 1
        obs = self.np_random.integers(0, 256, (4, 36, 36), dtype=np.uint8)
        return obs, float(action), self.t == 7, False, {}


gym.register("ScnTest/TinyImages-v0", entry_point=TinyImages)


@pytest.mark.parametrize(("env_id", "spec", "num_envs", "normalise"), [
    ("Pendulum-v1", "scn-16", 2, True),
    ("Pendulum-v1", "loco-4", 1, True),
    ("CartPole-v1", "mlp-16", 3, True),
    ("ScnTest/TinyImages-v0", "cnn-scn-8", 2, False),
])
def test_rollout_actions_come_from_the_recorded_observations(env_id, spec, num_envs, normalise):
    steps = 40
    envs = make_host_envs(env_id, num_envs, seed=0)
    policy = make_policy(spec, "ppo", envs.observation_space, envs.action_space)
    params = policy.init(jax.random.key(0))
    params = jax.tree.map(lambda p: p + 0.5 * jax.random.normal(jax.random.key(1), p.shape),
                          params)
    cfg = PPOConfig(norm_obs=normalise, norm_reward=normalise)
    agent = HostAgent(policy, cfg, num_envs, seed=4)
    noise = HostAgent(policy, cfg, num_envs, seed=4).draw_noise(steps, num_envs)  # the same draw
    agent.set_params(params)
    obs_n = agent.observe(envs.reset())
    batch, next_obs, finished = collect(envs, agent, obs_n, steps)

    assert batch.obs.shape == (steps, num_envs, *policy.obs_shape)
    np.testing.assert_array_equal(batch.obs[0], obs_n)
    np.testing.assert_array_equal(batch.last_obs, next_obs)
    flat_obs = batch.obs.reshape(steps * num_envs, *policy.obs_shape)
    out = np.asarray(policy.apply(params, flat_obs, batch.times.reshape(-1)))
    out = out.reshape(steps, num_envs, -1)
    if policy.head == "gaussian":
        std = np.exp(np.asarray(params["params"]["log_std"]))
        np.testing.assert_allclose(batch.actions, out + std * noise, atol=2e-5)
        # what env 0 got since its episode began (Pendulum: no episode ended)
        low, high = envs.action_space.low, envs.action_space.high
        np.testing.assert_allclose(np.asarray(envs._actions[0]),
                                   np.clip(batch.actions[:, 0], low, high), atol=1e-6)
        assert (np.abs(batch.actions) > high).any()  # the clip was exercised
    else:
        cdf = np.cumsum(np.exp(out - out.max(-1, keepdims=True)), axis=-1)
        expected = np.minimum((cdf <= noise * cdf[..., -1:]).sum(-1), out.shape[-1] - 1)
        np.testing.assert_array_equal(batch.actions, expected)
    if policy.needs_time:  # time since the episode began: step * dt
        np.testing.assert_allclose(batch.times[:, 0], np.arange(steps) * envs.dt, rtol=1e-6)
    if env_id.startswith("ScnTest"):  # 7-step episodes, reward = action (not normalised)
        assert [t for t, _ in finished] == [t for t in range(6, steps, 7) for _ in range(num_envs)]
        np.testing.assert_array_equal(batch.rewards, batch.actions)


class Cut(gym.Env):
    """Observation = the step count; episodes end at step 5, by termination when the episode
    started with an even seed draw, else by a time limit (truncation)."""

    observation_space = gym.spaces.Box(-1e3, 1e3, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.terminates = 0, bool(self.np_random.integers(2))
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        end = self.t == 5
        return (np.full(1, self.t, np.float32), 1.0, end and self.terminates,
                end and not self.terminates, {})


gym.register("ScnTest/Cut-v0", entry_point=Cut)


def test_bootstrap_truncation_records_the_final_observation_of_truncated_episodes_only():
    """SB3's time-limit bootstrap needs each truncated episode's last observation (before the
    reset) at the step it ended; terminated episodes get none; the flag off records nothing."""
    num_envs, steps = 3, 23
    envs = make_host_envs("ScnTest/Cut-v0", num_envs, seed=0)
    policy = make_policy("linear", "ppo", envs.observation_space, envs.action_space)
    params = policy.init(jax.random.key(0))
    cfg = PPOConfig(norm_obs=False, norm_reward=False, bootstrap_truncation=True)
    agent = HostAgent(policy, cfg, num_envs, seed=1)
    agent.set_params(params)
    batch, _, finished = collect(envs, agent, agent.observe(envs.reset()), steps)
    assert batch.truncated.shape == (steps, num_envs)
    cut = {(t, ep.env_index) for t, ep in finished if ep.truncated}
    ended = {(t, ep.env_index) for t, ep in finished}
    assert cut and cut != ended  # both kinds of ending happened
    assert {tuple(x) for x in np.argwhere(batch.truncated)} == cut
    for t, i in ended:
        assert batch.dones[t, i] == 1  # still an episode boundary for GAE
        assert batch.final_obs[t, i, 0] == (5.0 if (t, i) in cut else 0.0)
    off = HostAgent(policy, PPOConfig(norm_obs=False, norm_reward=False), num_envs, seed=1)
    off.set_params(params)
    envs2 = make_host_envs("ScnTest/Cut-v0", num_envs, seed=0)
    plain, _, _ = collect(envs2, off, off.observe(envs2.reset()), steps)
    assert plain.truncated is None and plain.final_obs is None
