"""PPO learns a continuous task with the paper's defaults, and a discrete one.

InvertedPendulum-v5 (max return 1000) in 40k steps, Baselines ppo2 defaults. Measured on the
development machine (seeds 1, 2; docs/results/trainers.md): both policies reach 1000 in their last
training episodes by iteration 17 of 20. Threshold: the deterministic policy (Gaussian mean)
averages at least 900 over 5 evaluation episodes.

CartPole-v1 (categorical head, max return 500) in 32k steps with 4 envs x 256 steps, 4 minibatches
x 4 epochs, learning rate 1e-3. Measured (seeds 1-3): the argmax policy averages 500 (scn-16) and
490-500 (mlp-64) over 5 evaluation episodes; threshold 400.
"""

import pytest

from scn.evaluate import evaluate, load_run
from scn.trainers import RunSpec, train
from scn.trainers.ppo import PPOConfig


@pytest.mark.parametrize("policy", ["scn-16", "mlp-64"])
def test_ppo_solves_inverted_pendulum(tmp_path, policy):
    out = tmp_path / policy
    summary = train(RunSpec("InvertedPendulum-v5", policy, 1, 40960, checkpoint_every=100),
                        PPOConfig(), str(out))
    assert summary.timesteps == 40960
    trained, config = load_run(out)
    result = evaluate(trained, config["env_id"], episodes=5, seed=100)
    assert result.mean >= 900, result.returns


@pytest.mark.parametrize("policy", ["scn-16", "mlp-64"])
def test_ppo_solves_cartpole(tmp_path, policy):
    out = tmp_path / policy
    cfg = PPOConfig(num_envs=4, num_steps=256, num_minibatches=4, update_epochs=4,
                    learning_rate=1e-3)
    train(RunSpec("CartPole-v1", policy, 1, 32768, checkpoint_every=100), cfg, str(out))
    trained, config = load_run(out)
    result = evaluate(trained, config["env_id"], episodes=5, seed=100)
    assert result.mean >= 400, result.returns
