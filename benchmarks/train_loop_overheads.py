"""Two per-iteration costs of the PPO training loop, each against what replaced it.

Run: .venv/bin/python benchmarks/train_loop_overheads.py

1. TensorBoard: tensorboardX's ``SummaryWriter.add_scalar`` (a multiprocessing queue to a writer
   thread, per scalar) against ``scn.rundir.EventLog`` (one event per call, written in
   place), for one driving iteration's worth: 15 progress scalars and ~100 episodes, logged
   per episode (as before) or as the iteration's mean (as now).
2. Each epoch's minibatch order for 8192 samples: ``jax.random.permutation`` and a single
   argsort of random bits inside XLA, against numpy's shuffle on the host (what PPO uses).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import jax
import numpy as np
from tensorboardX import SummaryWriter

from scn.rundir import EventLog

SAMPLES, PROGRESS, EPISODES, REPEATS = 8192, 15, 100, 50


def per_call_ms(fn, repeats: int = REPEATS) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best * 1e3


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        writer = SummaryWriter(str(Path(tmp) / "tbx"), flush_secs=30)
        step = iter(range(10**9))

        def before():  # every episode's return and length, then the progress scalars
            s = next(step)
            for _ in range(EPISODES):
                writer.add_scalar("charts/episodic_return", 1.0, s)
                writer.add_scalar("charts/episodic_length", 300, s)
            for k in range(PROGRESS):
                writer.add_scalar(f"losses/x{k}", 1.0, s)

        (Path(tmp) / "log").mkdir()
        log = EventLog(Path(tmp) / "log")

        def now():
            s = next(step)
            log.scalars({"charts/episodic_return": 1.0, "charts/episodic_length": 300}, s)
            log.scalars({f"losses/x{k}": 1.0 for k in range(PROGRESS)}, s)
            log.flush()

        tbx, ours = per_call_ms(before, 10), per_call_ms(now)
        writer.close()
        log.close()
    print(f"TensorBoard logging of one iteration ({PROGRESS} scalars, {EPISODES} episodes):")
    print(f"  tensorboardX SummaryWriter, per episode:  {tbx:7.2f} ms")
    print(f"  EventLog, episodes as their mean:         {ours:7.2f} ms  ({tbx / ours:.0f}x less)")

    key = jax.random.key(0)
    permutation = jax.jit(lambda k: jax.random.permutation(k, SAMPLES))
    argsort = jax.jit(lambda k: jax.numpy.argsort(jax.random.bits(k, (SAMPLES,))))
    rng = np.random.default_rng(0)
    times = {"jax.random.permutation (XLA)": per_call_ms(lambda: permutation(key)
                                                         .block_until_ready()),
             "argsort of random bits (XLA)": per_call_ms(lambda: argsort(key)
                                                         .block_until_ready()),
             "numpy permutation (host)": per_call_ms(lambda: rng.permutation(SAMPLES))}
    print(f"One epoch's order of {SAMPLES} samples:")
    for name, ms in times.items():
        print(f"  {name:30} {ms:6.3f} ms")


if __name__ == "__main__":
    main()
