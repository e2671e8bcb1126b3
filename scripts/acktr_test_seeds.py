"""The ACKTR learning test's configuration over several seeds (for docs/results/reduced-budget.md).

Usage: python scripts/acktr_test_seeds.py [--steps 60000] [--seeds 1 2 3] [--policies scn-16 mlp-64]
Trains ACKTR on InvertedPendulum-v5 with the test's settings (batches of 1,000 steps, KL target
0.01, KL clip 0.1) for each policy and seed, and prints one row per policy: each seed's
deterministic evaluation over 5 episodes (reset seeds 100..104), which the test requires to be at
least 900, and how many seeds pass. Runs in this process, with the caller's OpenBLAS threads.
"""

from __future__ import annotations

import argparse
import tempfile

from scn.evaluate import evaluate, load_run
from scn.trainers import RunSpec, train
from scn.trainers.acktr import ACKTRConfig

ENV = "InvertedPendulum-v5"
# the same settings as FAST in tests/learning/test_acktr_learns.py; change both together
TEST_CONFIG = ACKTRConfig(batch_steps=1000, desired_kl=0.01, kl_clip=0.1)


def evaluation(policy: str, seed: int, steps: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        train(RunSpec(ENV, policy, seed, steps, checkpoint_every=100), TEST_CONFIG, tmp + "/run")
        trained, config = load_run(tmp + "/run")
        return evaluate(trained, config["env_id"], episodes=5, seed=100).mean


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--policies", nargs="+", default=["scn-16", "mlp-64"])
    args = parser.parse_args()
    print(f"| policy | steps | {' | '.join(f'seed {s}' for s in args.seeds)} | at least 900 |")
    print(f"| --- | ---: | {' | '.join('---:' for _ in args.seeds)} | ---: |")
    for policy in args.policies:
        means = [evaluation(policy, seed, args.steps) for seed in args.seeds]
        cells = " | ".join(f"{m:.0f}" for m in means)
        passed = sum(m >= 900 for m in means)
        print(f"| {policy} | {args.steps} | {cells} | {passed} of {len(means)} |", flush=True)


if __name__ == "__main__":
    main()
