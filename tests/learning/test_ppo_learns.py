"""PPO with the paper's defaults learns InvertedPendulum-v5 (max return 1000) in 40k steps.

Measured on the development machine (seeds 1, 2; docs/results.md): both policies reach 1000 in
their last training episodes by iteration 17 of 20. Threshold: the deterministic policy (Gaussian
mean) averages at least 900 over 5 evaluation episodes. About 25 s per policy on 2 cores.
"""

import pytest

from scn.evaluate import evaluate, load_run
from scn.trainers.ppo import PPOConfig, RunSpec, train_ppo


@pytest.mark.parametrize("policy", ["scn-16", "mlp-64"])
def test_ppo_solves_inverted_pendulum(tmp_path, policy):
    out = tmp_path / policy
    summary = train_ppo(RunSpec("InvertedPendulum-v5", policy, 1, 40960, checkpoint_every=100),
                        PPOConfig(), str(out))
    assert summary["timesteps"] == 40960
    trained, config = load_run(out)
    result = evaluate(trained, config["env_id"], episodes=5, seed=100)
    assert result.mean >= 900, result.returns
