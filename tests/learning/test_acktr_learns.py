"""ACKTR's continuous variant (Baselines' acktr_cont on kfac-jax) solves InvertedPendulum-v5.

Baselines' settings (batches of 2,500 steps, a KL target of 0.002) need many more steps here;
batches of 1,000 steps, a KL target of 0.01 and a KL clip of 0.1 take SCN-16 and MLP-64 to the
maximum deterministic return (docs/results/reduced-budget.md has both measurements).
60k steps, not 40k: at 40k some seeds' runs have not settled yet, and which ones depends on the
host's rounding (docs/results/reduced-budget.md).
Threshold: the final deterministic policy averages at least 900 over 5 evaluation episodes.
"""

import pytest

from scn.evaluate import evaluate, load_run
from scn.trainers import RunSpec, train
from scn.trainers.acktr import ACKTRConfig

FAST = ACKTRConfig(batch_steps=1000, desired_kl=0.01, kl_clip=0.1)


@pytest.mark.parametrize("policy", ["scn-16", "mlp-64"])
def test_acktr_solves_inverted_pendulum(tmp_path, policy):
    out = tmp_path / policy
    train(RunSpec("InvertedPendulum-v5", policy, 1, 60_000, checkpoint_every=100), FAST, str(out))
    trained, config = load_run(out)
    result = evaluate(trained, config["env_id"], episodes=5, seed=100)
    assert result.mean >= 900, result.returns
