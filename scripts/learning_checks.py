"""The learning tests' configurations, with their numbers printed (for docs/results/trainers.md).

Usage: python scripts/learning_checks.py OUT_DIR
PPO (ppo2 defaults, 40,960 steps) and ES (sigma 0.1, lr 0.01) on InvertedPendulum-v5; prints the
last training iterations' recent returns and the deterministic policy's evaluation over 5 episodes
(reset seeds 100..104), which the tests require to be at least 900.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from scn.evaluate import evaluate, load_run
from scn.trainers import RunSpec, train
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig

ENV = "InvertedPendulum-v5"


def report(label: str, out: Path, column: str) -> None:
    with open(out / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    first_1000 = next((r["timesteps"] for r in rows if r[column] and
                       float(r[column]) >= 1000), "never")
    policy, _ = load_run(out)
    res = evaluate(policy, ENV, episodes=5, seed=100)
    print(f"| {label} | {rows[-1]['timesteps']} | {first_1000} | {res.mean:.0f} +- {res.std:.0f} |")


def main(root: str) -> None:
    root_dir = Path(root)
    print(f"| run | steps | first step with {ENV} return 1000 | evaluation (5 episodes) |")
    print("| --- | ---: | ---: | ---: |")
    for policy in ("scn-16", "mlp-64"):
        out = root_dir / f"ppo-{policy}"
        train(RunSpec(ENV, policy, 1, 40960, checkpoint_every=100), PPOConfig(), str(out))
        report(f"PPO {policy}, seed 1", out, "ep_return_mean")
    for policy, population, seed, steps in (("linear", 20, 1, 250_000),
                                            ("scn-16", 40, 2, 250_000)):
        out = root_dir / f"es-{policy}"
        train(RunSpec(ENV, policy, seed, steps, checkpoint_every=100),
                 ESConfig(population=population), str(out))
        report(f"ES {policy}, population {population}, seed {seed}", out, "theta_return")


if __name__ == "__main__":
    main(sys.argv[1])
