"""ACKTR's training cost per env step against our PPO's, and the split of an ACKTR iteration.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/acktr_speed.py [--env HalfCheetah-v5]
     [--policy scn-16] [--iterations 6]

(``OPENBLAS_NUM_THREADS=1`` as the ``scn`` command sets it; without it OpenBLAS's spinning
workers slow ACKTR's K-FAC steps, docs/benchmarks.md. The first line printed says which.)

Both learners are built in this process on the same env and policy spec with their defaults
(ACKTR: Baselines' acktr_cont, batches of > 2,500 steps of whole episodes, one policy K-FAC step
and 25 value-net K-FAC steps per iteration; PPO: Baselines ppo2, 2,048 steps, 10 epochs x 32
minibatches of Adam). After one warm-up iteration each (compilation), they alternate iterations
so that a change in the machine's load hits both; the table gives the env steps per second of
whole iterations (rollout + update) and their ratio.

The ACKTR split times its parts on the last iteration's batch: the rollout (the episodes), and
for each K-FAC optimizer (policy, value net) the parts of a step, from three kinds of step:
steps with the curvature statistics turned off (gradient, preconditioning with the cached
inverse, the trust-region clip and the momentum update: "update"), steps with statistics but
no eigendecomposition ("curvature statistics" = their difference) and steps that also
recompute the inverse ("inverse" = that difference, amortised over ``inverse_every``).

Last, one value-net K-FAC step (all three parts) on batches of the full padded size down to 35
rows: the part of a step that does not shrink with the batch is per-dispatch overhead, the rest
is the arithmetic Baselines' protocol asks for.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import numpy as np

from scn.trainers import RunSpec
from scn.trainers import acktr_kfac as kf
from scn.trainers.acktr import ACKTRConfig, ContinuousACKTR
from scn.trainers.ppo import PPOConfig, PPOLearner


def timed_iterations(learners: dict, iterations: int) -> dict[str, float]:
    """Env steps per second of each learner over ``iterations`` alternating iterations."""
    steps = {k: 0 for k in learners}
    wall = {k: 0.0 for k in learners}
    for learner in learners.values():
        learner.start()
        learner.iterate(0)  # compile
    for i in range(1, iterations + 1):
        for name, learner in learners.items():
            start = time.perf_counter()
            it = learner.iterate(i)
            wall[name] += time.perf_counter() - start
            steps[name] += it.steps
    return {k: steps[k] / wall[k] for k in learners}


def step_parts(loss, estimator_loss, params, batch, cfg_kwargs: dict, lr: float, damping: float,
               repeats: int) -> dict[str, float]:
    """Seconds per K-FAC step: update alone, curvature statistics, one eigendecomposition."""
    def per_step(kind: str) -> list[float]:
        opt = kf.make_optimizer(loss, estimator_loss, **cfg_kwargs,
                                modifiable_attribute_exceptions=("_curvature_update_period",))
        step = kf.KfacStep(opt, params, batch, jax.random.key(0), "bench")
        if kind == "no_stats":
            opt._curvature_update_period = 10 ** 9  # statistics never refreshed
        p = jax.tree.map(np.copy, params)
        times = []
        for i in range(2 * repeats + 2):
            start = time.perf_counter()
            p, _ = step.step(p, batch, jax.random.key(i), lr, 0.9, damping)
            jax.block_until_ready(p)
            times.append(time.perf_counter() - start)
        return times[2:]  # the first two compile (inverse and no-inverse step)

    every = cfg_kwargs["inverse_every"]
    full = per_step("full")
    no_stats = per_step("no_stats")
    inverse_steps = [t for i, t in enumerate(full) if i % every == 0]
    plain_steps = [t for i, t in enumerate(full) if i % every != 0] or inverse_steps
    update = float(np.median([t for i, t in enumerate(no_stats) if i % every != 0] or no_stats))
    stats = max(0.0, float(np.median(plain_steps)) - update)
    inverse = max(0.0, float(np.median(inverse_steps)) - float(np.median(plain_steps)))
    return {"update": update, "stats": stats, "inverse": inverse / every}


def vf_batch_of(learner: ContinuousACKTR, rows: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"x": rng.standard_normal((rows, learner.vf_width), np.float32),
            "y": rng.standard_normal(rows, np.float32), "mask": np.ones(rows, np.float32)}


def vf_kwargs(cfg: ACKTRConfig, estimator_rows: int) -> dict:
    return {"momentum": cfg.momentum, "estimator_rows": estimator_rows, "clip_kl": cfg.vf_kl_clip,
            "stats_decay": cfg.vf_stats_decay, "inverse_every": cfg.vf_inverse_every}


def vf_step_by_rows(learner: ContinuousACKTR, repeats: int) -> dict[int, float]:
    """Seconds per value-net K-FAC step (all three parts) against the rows of its batch: what
    is per-dispatch overhead and what grows with the batch."""
    cfg, out = learner.cfg, {}
    for rows in (learner.capacity, learner.capacity // 2, learner.capacity // 10, 35):
        parts = step_parts(*learner.losses["vf"], learner.vf_params, vf_batch_of(learner, rows),
                           vf_kwargs(cfg, min(rows, cfg.batch_steps)),
                           cfg.vf_learning_rate * (1 - cfg.momentum), cfg.vf_damping, repeats)
        out[rows] = sum(parts.values())
    return out


def acktr_split(learner: ContinuousACKTR, repeats: int) -> dict[str, float]:
    """Seconds per iteration in rollout, curvature statistics, inverse and update."""
    cfg = learner.cfg
    start = time.perf_counter()
    steps = learner._rollout()[1][-1].stop
    rollout = (time.perf_counter() - start) * cfg.batch_steps / steps
    cap = learner.capacity
    rng = np.random.default_rng(0)
    pi_batch = {"obs": rng.standard_normal((cap, learner.policy.obs_shape[0]), np.float32),
                "times": np.zeros(cap, np.float32),
                "actions": rng.standard_normal((cap, learner.policy.action.dim), np.float32),
                "adv": rng.standard_normal(cap, np.float32), "mask": np.ones(cap, np.float32)}
    vf_batch = vf_batch_of(learner, cap)
    common = {"momentum": cfg.momentum, "estimator_rows": cfg.batch_steps}
    pi = step_parts(*learner.losses["policy"], learner.pi_params, pi_batch,
                    {**common, "clip_kl": cfg.kl_clip, "stats_decay": cfg.stats_decay,
                     "inverse_every": cfg.inverse_every},
                    learner.step_size * (1 - cfg.momentum), cfg.damping, repeats)
    vf = step_parts(*learner.losses["vf"], learner.vf_params, vf_batch,
                    vf_kwargs(cfg, cfg.batch_steps),
                    cfg.vf_learning_rate * (1 - cfg.momentum), cfg.vf_damping, repeats)
    n = cfg.vf_iters
    return {"rollout": rollout, "curvature statistics": pi["stats"] + n * vf["stats"],
            "inverse": pi["inverse"] + n * vf["inverse"], "update": pi["update"] + n * vf["update"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--policy", default="scn-16")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "unset (one per core)")
    print(f"OPENBLAS_NUM_THREADS={blas}\n")
    run = RunSpec(args.env, args.policy, 1, 10 ** 7)
    acktr = ContinuousACKTR(run, ACKTRConfig())
    ppo = PPOLearner(run, PPOConfig())
    try:
        sps = timed_iterations({"acktr": acktr, "ppo": ppo}, args.iterations)
        print_speed(args, sps)
        split = acktr_split(acktr, args.repeats)
        by_rows = vf_step_by_rows(acktr, args.repeats)
    finally:
        acktr.close()
        ppo.close()
    total = sum(split.values())
    print("\n| ACKTR part (per 2,500-step iteration) | ms | share |")
    print("| --- | ---: | ---: |")
    for k, v in split.items():
        print(f"| {k} | {1e3 * v:.1f} | {100 * v / total:.0f}% |")
    kfac_per_step = (total - split["rollout"]) / acktr.cfg.batch_steps
    print(f"\nK-FAC parts alone per env step / PPO's whole cost per step: "
          f"{kfac_per_step * sps['ppo']:.2f} (the ratio with a rollout that cost nothing)")
    print("\n| value-net batch rows | ms per K-FAC step (update + statistics + inverse) |")
    print("| ---: | ---: |")
    for rows, sec in by_rows.items():
        print(f"| {rows} | {1e3 * sec:.2f} |")


def print_speed(args, sps: dict) -> None:
    print("| env | policy | ACKTR steps/s | PPO steps/s | ACKTR cost per step / PPO's |")
    print("| --- | --- | ---: | ---: | ---: |")
    print(f"| {args.env} | {args.policy} | {sps['acktr']:.0f} | {sps['ppo']:.0f} | "
          f"{sps['ppo'] / sps['acktr']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
