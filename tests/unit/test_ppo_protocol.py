"""PPO's two protocols (``PPOConfig.protocol``): ppo2 as the paper could run it (baselines-2018:
constant learning rate, the raw Gaussian sample sent to the env, the running return never reset)
and as it became (baselines-2019: annealed, clipped, reset), each part also its own setting."""

import csv
import json
from typing import ClassVar, NamedTuple

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scn.envs.jax_envs import spaces
from scn.envs.vector import make_host_envs
from scn.errors import ScnError
from scn.policies import make_policy
from scn.trainers import RunSpec, train
from scn.trainers.base import config_record
from scn.trainers.jax_collector import JaxCollector
from scn.trainers.ppo import PROTOCOLS, HostAgent, PPOConfig, collect, make_optimizer

PAPER = PPOConfig(protocol="baselines-2018")


class Probe(gym.Env):
    """Records every action ``step`` is given; episodes of 6 steps, reward 1 per step."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    received: ClassVar[list[np.ndarray]] = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

    def step(self, action):
        Probe.received.append(np.array(action, np.float32))
        self.t += 1
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), 1.0, self.t == 6, False, {}


gym.register("ScnTest/Probe-v0", entry_point=Probe)


def test_the_protocols_and_their_parts():
    assert PPOConfig().parts == PROTOCOLS["baselines-2019"] == (True, True, True)
    assert PAPER.parts == PROTOCOLS["baselines-2018"] == (False, False, False)
    # each part is its own setting, over either protocol
    assert PPOConfig(protocol="baselines-2018", anneal_lr=True).parts == (True, False, False)
    assert PPOConfig(clip_actions=False).parts == (True, False, True)
    # equal when they train alike; config.json records the parts as they run
    assert PPOConfig(anneal_lr=True) == PPOConfig() != PAPER
    assert hash(PPOConfig(reset_return=True)) == hash(PPOConfig())
    record = config_record(PAPER)
    assert (record["protocol"], record["anneal_lr"], record["clip_actions"],
            record["reset_return"]) == ("baselines-2018", False, False, False)


@pytest.mark.parametrize("kwargs", [{"protocol": "baselines-2017"}, {"clip_actions": 1},
                                    {"reset_return": "no"}])
def test_bad_protocol_settings_are_refused(kwargs):
    with pytest.raises(ScnError, match="PPOConfig"):
        PPOConfig(**kwargs)


def _probe_rollout(cfg: PPOConfig, steps: int = 30):
    envs = make_host_envs("ScnTest/Probe-v0", 1, seed=0)
    policy = make_policy("scn-16", "ppo", envs.observation_space, envs.action_space)
    agent = HostAgent(policy, cfg, 1, seed=3)
    agent.set_params(policy.init(jax.random.key(0)))
    Probe.received.clear()
    batch, _, finished = collect(envs, agent, agent.observe(envs.reset()), steps)
    envs.close()
    return batch, np.array(Probe.received), agent, finished


def test_baselines_2018_sends_the_raw_sample_to_env_step():
    """The Gaussian sample (std 1 at init: a third of its entries beyond +-1) reaches
    ``env.step`` as drawn under baselines-2018, clipped to the bounds under baselines-2019;
    the stored actions are the raw sample under both."""
    raw_batch, raw_received, _, _ = _probe_rollout(PAPER)
    batch, received, _, _ = _probe_rollout(PPOConfig())
    np.testing.assert_array_equal(raw_batch.actions, batch.actions)  # same draws
    actions = batch.actions[:, 0]
    assert (np.abs(actions) > 1).mean() > 0.1
    np.testing.assert_array_equal(raw_received, actions)
    np.testing.assert_array_equal(received, np.clip(actions, -1, 1))


def test_the_running_return_carries_over_episode_ends_under_baselines_2018():
    """Reward 1 per step, 6-step episodes: after 30 steps the running discounted return is
    sum_{k<30} gamma^k when it is never reset, and sum_{k<6} gamma^k when reset at each end."""
    gamma = PAPER.gamma
    _, _, agent, finished = _probe_rollout(PAPER)
    assert len(finished) == 5
    np.testing.assert_allclose(agent.ret, [sum(gamma ** k for k in range(30))], rtol=1e-12)
    _, _, agent, _ = _probe_rollout(PPOConfig())
    np.testing.assert_allclose(agent.ret, [0.0], atol=0)  # step 30 ended an episode
    _, _, agent, _ = _probe_rollout(PPOConfig(), steps=28)
    np.testing.assert_allclose(agent.ret, [sum(gamma ** k for k in range(4))], rtol=1e-12)


class EchoState(NamedTuple):
    t: jax.Array


class ActionEcho:
    """A functional env whose reward is the action it was given; episodes of 7 steps."""

    obs_size, act_size, action_low, action_high, dt, max_steps = 2, 1, -1.0, 1.0, 0.1, 7

    def reset_batch(self, keys):
        n = keys.shape[0]
        return EchoState(jnp.zeros(n, jnp.int32)), jnp.ones((n, 2), jnp.float32)

    def autoreset_step_batch(self, s, actions, keys):
        t = s.t + 1
        done = t == self.max_steps
        obs = jnp.stack([t / self.max_steps, jnp.ones_like(t)], axis=1).astype(jnp.float32)
        return EchoState(jnp.where(done, 0, t)), obs, actions[:, 0], done, {}


@pytest.mark.parametrize("protocol", ["baselines-2018", "baselines-2019"])
def test_the_xla_rollout_follows_the_protocol_too(protocol):
    env = ActionEcho()
    policy = make_policy("mlp-8", "ppo", *spaces(env))
    cfg = PPOConfig(protocol=protocol, num_envs=4, num_steps=60, num_minibatches=4,
                    norm_reward=False)
    collector = JaxCollector(env, policy, cfg, seed=0)
    batch, _ = collector.collect(policy.init(jax.random.key(1)))
    actions, received = np.asarray(batch.actions[..., 0]), np.asarray(batch.rewards)
    assert (np.abs(actions) > 1).any()
    expected = actions if protocol == "baselines-2018" else np.clip(actions, -1, 1)
    np.testing.assert_array_equal(received, expected)
    # the running return: 0 after the last step (which ends an episode: 63 = 9 x 7) only
    # when it is reset
    reset = PPOConfig(protocol=protocol, num_envs=4, num_steps=63, num_minibatches=4)
    collector = JaxCollector(env, policy, reset, seed=0)
    batch, finished = collector.collect(policy.init(jax.random.key(1)))
    assert len(finished) == 4 * 9 and np.asarray(batch.dones[-1]).all()
    ret = np.asarray(collector.carry.ret)
    assert (ret == 0).all() == (protocol == "baselines-2019") and (ret == 0).any() == (
        protocol == "baselines-2019")


def _progress(out):
    with open(out / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_a_run_records_its_protocol_and_keeps_its_learning_rate_constant(tmp_path):
    small = dict(num_steps=64, num_minibatches=2, update_epochs=1)
    spec = RunSpec("Pendulum-v1", "scn-16", 1, 256)
    train(spec, PPOConfig(protocol="baselines-2018", **small), tmp_path / "paper")
    train(spec, PPOConfig(**small), tmp_path / "later")
    paper = [float(r["learning_rate"]) for r in _progress(tmp_path / "paper")]
    later = [float(r["learning_rate"]) for r in _progress(tmp_path / "later")]
    assert paper == [3e-4] * 4
    assert later == pytest.approx([3e-4 * (1 - k / 4) for k in range(4)])
    config = json.loads((tmp_path / "paper" / "config.json").read_text())["ppo"]
    assert (config["protocol"], config["anneal_lr"], config["clip_actions"],
            config["reset_return"]) == ("baselines-2018", False, False, False)
    config = json.loads((tmp_path / "later" / "config.json").read_text())["ppo"]
    assert (config["protocol"], config["anneal_lr"], config["clip_actions"],
            config["reset_return"]) == ("baselines-2019", True, True, True)


@pytest.mark.parametrize("protocol", ["baselines-2018", "baselines-2019"])
def test_the_optimizer_steps_with_the_protocols_learning_rate(protocol):
    """With the same gradient every step, Adam's step is the learning rate in each coordinate
    (m / sqrt(v) = 1): constant over the run under baselines-2018, annealed per update under
    baselines-2019 (Baselines' schedule, constant within an update)."""
    cfg = PPOConfig(protocol=protocol, num_steps=64, num_minibatches=2, update_epochs=1)
    opt = make_optimizer(cfg, num_updates=4)
    params = {"w": jnp.zeros(3)}
    grads = {"w": jnp.array([0.1, -0.2, 0.05])}
    state, steps = opt.init(params), []
    for _ in range(8):  # 4 updates x 2 minibatches
        updates, state = opt.update(grads, state, params)
        steps.append(float(jnp.abs(updates["w"]).max()))
    expected = [3e-4] * 8 if protocol == "baselines-2018" else [
        3e-4 * (1 - k // 2 / 4) for k in range(8)]
    np.testing.assert_allclose(steps, expected, rtol=1e-3)
