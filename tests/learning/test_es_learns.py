"""OpenAI-ES with the paper's sigma 0.1 and lr 0.01 solves InvertedPendulum-v5 (max 1000).

Measured on the development machine (docs/results/trainers.md): linear reaches 1000 with its
unperturbed policy by ~141k steps (population 20, seed 1), scn-16 by ~91k (population 40, seed 2);
each runs 250k. Threshold: the final deterministic policy averages at least 900 over 5 evaluation
episodes.
"""

import pytest

from scn.evaluate import evaluate, load_run
from scn.trainers import RunSpec, train
from scn.trainers.es import ESConfig


@pytest.mark.parametrize(("policy", "population", "seed", "steps"),
                         [("linear", 20, 1, 250_000), ("scn-16", 40, 2, 250_000)])
def test_es_solves_inverted_pendulum(tmp_path, policy, population, seed, steps):
    out = tmp_path / policy
    train(RunSpec("InvertedPendulum-v5", policy, seed, steps, checkpoint_every=100),
             ESConfig(population=population), str(out))
    trained, config = load_run(out)
    result = evaluate(trained, config["env_id"], episodes=5, seed=100)
    assert result.mean >= 900, result.returns
