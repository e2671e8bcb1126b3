"""Two ACKTR trainings side by side, as a sweep with ``--workers 2`` runs them on two cores: what
the BLAS and XLA thread pools of each process cost the other.

Run: .venv/bin/python benchmarks/sweep_threads.py [--env Humanoid-v5] [--policies scn-16 mlp-64]
     [--iterations 3]

For each setting of the thread environment variables, the two policies' learners (ACKTR's
defaults, Baselines' acktr_cont) are built in two processes started together; each times
``--iterations`` iterations after one warm-up iteration (compilation). The table gives the mean
seconds per iteration of each process and the ratio to the default setting. The settings:

* default: every pool sized to the machine (as ``scn train`` ran before it set
  ``OPENBLAS_NUM_THREADS=1``);
* ``OPENBLAS_NUM_THREADS=1``: one thread for the OpenBLAS that scipy ships, behind jaxlib's
  LAPACK calls on the CPU (K-FAC's eigendecompositions); its idle workers spin;
* both pools at one thread: the above and XLA:CPU's Eigen pool at one thread
  (``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``).

The caller's own ``OPENBLAS_NUM_THREADS`` and ``XLA_FLAGS`` are left out of every setting.

``--alone`` adds each setting with one process only, for reference.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "XLA_FLAGS")
SETTINGS = {
    "default": {},
    "OPENBLAS_NUM_THREADS=1": {"OPENBLAS_NUM_THREADS": "1"},
    "both pools at one thread": {
        "OPENBLAS_NUM_THREADS": "1",
        "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"},
}


def worker(env: str, policy: str, iterations: int) -> None:
    """Time ``iterations`` ACKTR iterations after a warm-up; print one JSON line."""
    from scn.trainers import RunSpec
    from scn.trainers.acktr import ACKTRConfig, ContinuousACKTR

    learner = ContinuousACKTR(RunSpec(env, policy, 1, 10**7), ACKTRConfig())
    learner.iterate(0)
    steps, t0 = 0, time.perf_counter()
    for i in range(1, iterations + 1):
        steps += learner.iterate(i).steps
    wall = time.perf_counter() - t0
    learner.close()
    print(json.dumps({"policy": policy, "s_per_iteration": wall / iterations,
                      "steps": steps}))


def run_setting(extra: dict, env: str, policies: list[str], iterations: int) -> dict[str, float]:
    environ = {k: v for k, v in os.environ.items() if k not in THREAD_VARS} | extra
    procs = []
    for policy in policies:
        cmd = [sys.executable, __file__, "--worker", policy, "--env", env,
               "--iterations", str(iterations)]
        procs.append(subprocess.Popen(cmd, env=environ, stdout=subprocess.PIPE, text=True))
    out = {}
    for proc in procs:
        stdout, _ = proc.communicate()
        if proc.returncode:
            raise SystemExit(f"a worker failed (exit {proc.returncode})")
        row = json.loads(stdout.strip().splitlines()[-1])
        out[row["policy"]] = row["s_per_iteration"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="Humanoid-v5")
    ap.add_argument("--policies", nargs="+", default=["scn-16", "mlp-64"])
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--alone", action="store_true")
    ap.add_argument("--worker", metavar="POLICY", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.env, args.worker, args.iterations)
        return
    print(f"{args.env}, ACKTR, {len(os.sched_getaffinity(0))} cores; seconds per iteration "
          f"(mean of {args.iterations} after a warm-up), {' and '.join(args.policies)} "
          "side by side")
    base = None
    cases = [(name, extra, args.policies) for name, extra in SETTINGS.items()]
    if args.alone:
        cases += [(f"{name}, alone", extra, [args.policies[0]]) for name, extra in SETTINGS.items()]
    for name, extra, policies in cases:
        times = run_setting(extra, args.env, policies, args.iterations)
        mean = sum(times.values()) / len(times)
        base = base or mean
        cells = "  ".join(f"{p} {t:6.2f}" for p, t in times.items())
        print(f"{name:>34}: {cells}   mean {mean:6.2f}  (x{base / mean:4.2f} default's speed)")


if __name__ == "__main__":
    main()
