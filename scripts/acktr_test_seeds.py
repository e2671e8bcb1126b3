"""The ACKTR learning test's configuration over several seeds (for docs/results/reduced-budget.md).

Usage: python scripts/acktr_test_seeds.py [--steps 60000] [--seeds 1 2 3] [--policies scn-16 mlp-64]
Trains ACKTR on InvertedPendulum-v5 with the test's settings (batches of 1,000 steps, KL target
0.01, KL clip 0.1) for each policy and seed, and prints one row per policy and seed: the best mean
of 10 consecutive training returns (the test requires at least 800), the final deterministic
policy's evaluation over 5 episodes, reset seeds 100..104 (the test requires at least 500), and
whether both hold. Runs in this process, with the caller's OpenBLAS threads and XLA flags.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from scn import rundir
from scn.evaluate import evaluate, load_run
from scn.trainers import RunSpec, train
from scn.trainers.acktr import ACKTRConfig

ENV = "InvertedPendulum-v5"
# the same settings and thresholds as tests/learning/test_acktr_learns.py; change both together
TEST_CONFIG = ACKTRConfig(batch_steps=1000, desired_kl=0.01, kl_clip=0.1)
LEARNED, BALANCING = 800, 500


def run(policy: str, seed: int, steps: int) -> tuple[float, list[float]]:
    """The best 10-episode training mean and the final policy's 5 evaluation returns."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        train(RunSpec(ENV, policy, seed, steps, checkpoint_every=100), TEST_CONFIG, str(out))
        rows = rundir.read_progress(out)
        best = max(float(r["ep_return_mean"]) for r in rows if r["ep_return_mean"])
        trained, config = load_run(out)
        return best, evaluate(trained, config["env_id"], episodes=5, seed=100).returns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--policies", nargs="+", default=["scn-16", "mlp-64"])
    args = parser.parse_args()
    print("| policy | steps | seed | best training mean | final evaluation (returns) | passes |")
    print("| --- | ---: | ---: | ---: | --- | --- |")
    for policy in args.policies:
        for seed in args.seeds:
            best, returns = run(policy, seed, args.steps)
            mean = sum(returns) / len(returns)
            ok = "yes" if best >= LEARNED and mean >= BALANCING else "no"
            shown = ", ".join(f"{r:.0f}" for r in returns)
            row = f"| {policy} | {args.steps} | {seed} | {best:.0f} | {mean:.0f} ({shown}) | {ok} |"
            print(row, flush=True)


if __name__ == "__main__":
    main()
