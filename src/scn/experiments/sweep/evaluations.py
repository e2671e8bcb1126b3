"""The test-time evaluations of a sweep, run in the driver once its training is over.

They are cheap next to training and read finished runs only, so they need no executor: one pass
writes every evaluation whose runs have finished and whose file does not exist yet, and the next
sweep picks up the rest.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scn.errors import ScnError
from scn.experiments.sweep.grid import Cell, Evaluation, Sweep
from scn.fileio import atomic_write
from scn.rundir import SUMMARY

Echo = Callable[[str], None]


def evaluate_one(ev: Evaluation, root: Path, cache: dict[str, Any] | None = None,
                 archive: Path | None = None) -> dict[str, Any]:
    """Run one evaluation and return its JSON document (not written).

    ``cache`` maps run directories to loaded policies, so that a run read by several evaluations
    (every noise level of the robustness set) is loaded once. A source run that is not finished
    under ``root`` is read from ``archive``.
    """
    from scn.evaluate import evaluate, load_run
    from scn.policies import pseudo_scn

    cache = {} if cache is None else cache

    def policy_of(cell: Cell):
        if cell.run_dir not in cache:
            cache[cell.run_dir] = load_run(source_dir(cell, root, archive))[0]
        return cache[cell.run_dir]

    if ev.kind == "run":
        policy = policy_of(ev.sources[0])
    else:
        policy = pseudo_scn(policy_of(ev.sources[0]), policy_of(ev.sources[1]))
    std = ev.noise_std
    res = evaluate(policy, ev.env_id, ev.episodes, std if ev.noise == "action" else 0.0,
                   std if ev.noise == "obs" else 0.0, ev.module, ev.eval_seed)
    return {"env_id": ev.env_id, "algo": ev.algo, "policy": ev.label, "seed": ev.seed,
            "module": ev.module, "noise": ev.noise, "noise_std": ev.noise_std,
            "episodes": ev.episodes, "mean_return": res.mean, "std_return": res.std,
            "returns": [float(r) for r in res.returns],
            "sources": [c.run_dir for c in ev.sources]}


@dataclass
class EvaluationCounts:
    """What one pass over a sweep's evaluations did."""

    written: int = 0
    skipped: int = 0  # the file existed
    waiting: int = 0  # a source run has not finished
    failed: list[tuple[str, str]] = field(default_factory=list)  # (output, why)


def source_dir(cell: Cell, root: Path, archive: Path | None) -> Path:
    """Where a finished source run is: under ``root``, else in ``archive`` (if it is there)."""
    if archive is not None and not (root / cell.run_dir / SUMMARY).is_file() \
            and (archive / cell.run_dir / SUMMARY).is_file():
        return archive / cell.run_dir
    return root / cell.run_dir


def run_evaluations(sweep: Sweep, root: Path, echo: Echo,
                    archive: Path | None = None) -> EvaluationCounts:
    """Write every missing evaluation whose runs have finished; a failure is counted, not raised.
    Evaluations held by ``archive`` are skipped; source runs may be read from it."""
    counts = EvaluationCounts()
    cache: dict[str, Any] = {}
    for ev in sweep.evaluations:
        out = root / ev.output
        if out.exists() or (archive is not None and (archive / ev.output).exists()):
            counts.skipped += 1
            continue
        if not all((source_dir(c, root, archive) / SUMMARY).is_file() for c in ev.sources):
            counts.waiting += 1
            continue
        try:
            doc = evaluate_one(ev, root, cache, archive)
        except ScnError as e:
            counts.failed.append((ev.output, str(e)))
            echo(f"eval failed   {ev.output}: {e}")
            continue
        atomic_write(out, json.dumps(doc, indent=2).encode())
        counts.written += 1
        echo(f"eval written  {ev.output}: return {doc['mean_return']:.1f} +- "
             f"{doc['std_return']:.1f} over {ev.episodes} episodes")
    return counts
