"""ACKTR's continuous variant (Baselines' acktr_cont on kfac-jax) learns InvertedPendulum-v5.

Baselines' settings (batches of 2,500 steps, a KL target of 0.002) need many more steps here;
batches of 1,000 steps, a KL target of 0.01 and a KL clip of 0.1 take SCN-16 and MLP-64 to the
maximum return (docs/results/reduced-budget.md has both measurements).
Thresholds, over 60k steps: the stochastic training policy learns to balance (10 consecutive
training episodes average at least 800 of the maximum 1,000) and the final deterministic policy
still balances (it averages at least 500 over 5 evaluation episodes). Once learned, the final
iterate of this configuration wavers between the maximum and somewhat below it, and which runs end
below depends on the host's rounding, so the final policy is not held to the maximum
(docs/results/reduced-budget.md measures both quantities over seeds and roundings).
"""

import pytest

from scn import rundir
from scn.evaluate import evaluate, load_run
from scn.trainers import RunSpec, train
from scn.trainers.acktr import ACKTRConfig

FAST = ACKTRConfig(batch_steps=1000, desired_kl=0.01, kl_clip=0.1)


@pytest.mark.parametrize("policy", ["scn-16", "mlp-64"])
def test_acktr_learns_inverted_pendulum(tmp_path, policy):
    out = tmp_path / policy
    train(RunSpec("InvertedPendulum-v5", policy, 1, 60_000, checkpoint_every=100), FAST, str(out))
    curve = [float(r["ep_return_mean"]) for r in rundir.read_progress(out) if r["ep_return_mean"]]
    assert max(curve) >= 800, curve[-10:]
    trained, config = load_run(out)
    result = evaluate(trained, config["env_id"], episodes=5, seed=100)
    assert result.mean >= 500, result.returns
