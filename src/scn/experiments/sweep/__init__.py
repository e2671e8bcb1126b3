"""Sweeps: a grid of training runs plus the test-time evaluations that read them.

A ``Sweep`` is a tuple of ``Cell`` s (one training run each: a registered trainer, env, policy
spec, seed, budget, backend, trainer config) and a tuple of ``Evaluation`` s (a trained run, or two
summed into a pseudo-SCN, played under test-time noise or with one SCN stream). Under a runs
directory ``RUNS``::

    RUNS/sweep.json                            the manifest (written first)
    RUNS/<env>/<algo>/<policy>/seed-<n>/       one run directory per cell
    RUNS/<env>/<algo>/<policy>/seed-<n>.log    its stdout/stderr, appended per attempt
    RUNS/<env>/<algo>/<policy>/seed-<n>.lock   exists while a sweep (or scn train) writes it
    RUNS/evals/<env>/<algo>/<label>/seed-<n>/<module>_<noise>_<std>.json   one per evaluation

(``/`` in env ids becomes ``_``.) The manifest ``sweep.json``::

    {"format": "scn-sweep", "version": 1, "experiment": NAME, "description": TEXT,
     "cells": [{"path": "<env>/<algo>/<policy>/seed-<n>", "algo", "env_id", "policy", "seed",
                "total_timesteps", "checkpoint_every", "backend", "config": {trainer config},
                "status": "finished" | "failed" | "busy", "error": WHY}, ...],
     "evaluations": [{"path": "evals/.../<module>_<noise>_<std>.json", "kind": "run" | "pseudo",
                      "label", "env_id", "algo", "seed", "module", "noise", "noise_std",
                      "episodes", "eval_seed", "sources": [run paths], "status", "error"}, ...]}

(``status`` / ``error`` are recorded at the end of a sweep, for the entries it handled; paths
are relative to ``RUNS``; a cell without ``backend``, from an older manifest, trains on
gymnasium.) Each evaluation file holds exactly ``env_id, algo, policy`` (the label: the spec, or
``pseudo-scn-W``), ``seed`` (the training seed), ``module, noise, noise_std, episodes,
mean_return, std_return, returns`` and ``sources`` (run paths).

Running a sweep is idempotent: a run whose ``summary.json`` exists is skipped, one with a
matching ``config.json`` is resumed from its last checkpoint (a run with none yet starts again
from its first step), a missing one is started; existing evaluation files are kept. A run
directory that is not ours (corrupt ``config.json``, other settings, files without a config) is
reported and left untouched. With the local and Ray executors each run trains in its own process
(``python -m scn.cli train ...``), so a crash takes down that run only; one failed run is reported
with its error line and the others go on, and the sweep ends with a ``ScnError`` naming the failed
runs. Killing a sweep loses at most each run's work since its last checkpoint.

Two sweeps sharing a runs directory never train the same run at once: the driver holds an
exclusive ``flock`` on ``seed-<n>.lock`` while the run trains (``scn.rundir.RunLock``, the lock
``scn train`` takes too); a run locked by a live process is reported as ``busy`` and left to its
owner, and a ``scn train`` on it is refused.

Modules, by concern: ``grid`` (``Cell``, ``Evaluation``, ``Sweep``), ``manifest`` (sweep.json),
``plan`` (what to do with a run directory; ``preview_sweep``, what a sweep would do, for
``--dry-run``), ``executors`` (local, inline), ``ray_executor`` and ``travel`` (runs
shipped between Ray nodes and the driver), ``scheduler`` (``run_sweep``) and ``evaluations``.
Every public name is re-exported here.
"""

from __future__ import annotations

from scn.experiments.sweep.evaluations import (
    Echo,
    EvaluationCounts,
    evaluate_one,
    run_evaluations,
)
from scn.experiments.sweep.executors import (
    EXECUTORS,
    Executor,
    InlineExecutor,
    Job,
    LocalExecutor,
    Outcome,
    error_line,
    make_executor,
    run_train_command,
    train_command,
)
from scn.experiments.sweep.grid import (
    MANIFEST_FORMAT,
    Algo,
    Cell,
    Evaluation,
    Module,
    Noise,
    Sweep,
    algos,
    non_default_fields,
    with_overrides,
)
from scn.experiments.sweep.manifest import MANIFEST, load_manifest, write_manifest
from scn.experiments.sweep.plan import Plan, Preview, in_archive, plan_run, preview_sweep
from scn.experiments.sweep.ray_executor import RayExecutor
from scn.experiments.sweep.scheduler import Scheduler, SweepResult, run_sweep
from scn.rundir import RunLock

__all__ = [
    "EXECUTORS", "MANIFEST", "MANIFEST_FORMAT", "Algo", "Cell", "Echo", "Evaluation",
    "EvaluationCounts", "Executor", "InlineExecutor", "Job", "LocalExecutor", "Module", "Noise",
    "Outcome", "Plan", "Preview", "RayExecutor", "RunLock", "Scheduler", "Sweep", "SweepResult",
    "algos", "error_line", "evaluate_one", "in_archive", "load_manifest", "make_executor",
    "non_default_fields", "plan_run", "preview_sweep", "run_evaluations", "run_sweep",
    "run_train_command", "train_command", "with_overrides", "write_manifest",
]
