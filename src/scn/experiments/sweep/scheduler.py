"""``run_sweep``: train every cell not yet finished through an executor, then the evaluations.

The scheduling is a small class over explicit state (the pending cells, the jobs in flight, the
counts, the status recorded per run) rather than closures, so that its decisions (how many jobs
at once, skip, refuse, busy, done, resumed, failed) can be tested with an in-memory executor.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from scn.errors import ScnError
from scn.experiments.sweep.evaluations import Echo, run_evaluations
from scn.experiments.sweep.executors import Executor, Job, Outcome
from scn.experiments.sweep.grid import Cell, Sweep
from scn.experiments.sweep.manifest import write_manifest
from scn.experiments.sweep.plan import (
    archive_note,
    check_runs_root,
    in_archive,
    plan_run,
    with_note,
)
from scn.rundir import RunLock, lock_path, read_summary


def remove_temporary_files(run_dir: Path) -> None:
    """Delete the half-written ``.NAME.*.tmp`` files an atomic write leaves when it is killed."""
    for path in (*run_dir.glob(".*.tmp"), *run_dir.glob("*/.*.tmp")):
        path.unlink(missing_ok=True)


def _echo(line: str) -> None:
    print(line, flush=True)


@dataclass
class SweepResult:
    """Counts and failures of one ``run_sweep`` call."""

    runs: int = 0
    done: int = 0
    resumed: int = 0
    skipped: int = 0
    busy: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)  # (run dir, why)
    evals_written: int = 0
    evals_skipped: int = 0
    evals_waiting: int = 0
    evals_failed: list[tuple[str, str]] = field(default_factory=list)  # (output, why)

    @property
    def ok(self) -> bool:
        return not self.failed and not self.evals_failed

    def summary_line(self, name: str) -> str:
        line = (f"sweep {name}: {self.runs} runs: {self.done} done, {self.resumed} resumed, "
                f"{self.skipped} skipped, {self.busy} busy, {len(self.failed)} failed")
        n_evals = (self.evals_written + self.evals_skipped + self.evals_waiting +
                   len(self.evals_failed))
        if n_evals:
            line += (f"; {n_evals} evaluations: {self.evals_written} written, "
                     f"{self.evals_skipped} skipped, {self.evals_waiting} waiting for their "
                     f"runs, {len(self.evals_failed)} failed")
        return line

    def raise_for_failures(self) -> None:
        """A ScnError naming every failed run and evaluation (none: returns)."""
        if self.ok:
            return
        parts = []
        if self.failed:
            parts.append(f"{len(self.failed)} of {self.runs} runs failed: " +
                         "; ".join(f"{d} ({why})" for d, why in self.failed))
        if self.evals_failed:
            parts.append(f"{len(self.evals_failed)} evaluations failed: " +
                         "; ".join(f"{o} ({why})" for o, why in self.evals_failed))
        raise ScnError(". ".join(parts) + ". Rerun the same command to retry them, once the "
                       "cause is fixed (finished runs and written evaluations are kept; nothing "
                       "was deleted)")


class Scheduler:
    """Trains the cells of a sweep under ``root`` through ``executor``, ``slots`` at a time.

    Each cell is locked (``RunLock``; a run another live sweep holds is ``busy`` and left to it),
    planned (``plan_run``: finished runs are skipped, foreign directories refused) and submitted;
    each finished job releases its lock and is counted done, resumed or failed. ``status`` holds
    what the manifest records per run directory. One line per run goes to ``echo``.
    """

    def __init__(self, sweep: Sweep, root: Path, executor: Executor, echo: Echo = _echo,
                 archive: Path | None = None):
        self.sweep, self.root, self.executor, self.echo = sweep, root, executor, echo
        self.archive = archive  # a results archive (scn archive): its finished cells are skipped
        self.result = SweepResult(runs=len(sweep.cells))
        self.status: dict[str, dict[str, str]] = {}
        self.pending: deque[tuple[int, Cell]] = deque(enumerate(sweep.cells, 1))
        self.inflight: dict[int, Job] = {}
        self._width = len(str(len(sweep.cells)))
        self._walls: list[float] = []  # seconds of the runs this sweep trained from the start

    def report(self, index: int, state: str, cell: Cell, detail: str = "") -> None:
        self.status[cell.run_dir] = ({"status": "failed", "error": detail} if state == "failed"
                                     else {"status": "busy"} if state == "busy"
                                     else {"status": "finished"})
        self.echo(f"[{index:>{self._width}}/{len(self.sweep.cells)}] {state:<8} {cell.run_dir}"
                  + (f"  {detail}" if detail else ""))

    def launch(self, index: int, cell: Cell) -> Job | None:
        """Lock, plan and submit one cell; None when it needs no training (or may not have it)."""
        job = self.prepare(index, cell)
        if job is not None:
            self.submit(job)
        return job

    def launch_seeds(self, entries: list[tuple[int, Cell]]) -> None:
        """Lock and plan several seeds of one cell, and submit those that need training as
        groups (one process each, ``Job.members``): those to start, those to resume."""
        jobs = [job for job in (self.prepare(i, c) for i, c in entries) if job is not None]
        for resume in (False, True):
            group = [job for job in jobs if job.resume == resume]
            if group:
                group[0].members = tuple(group[1:])
                self.submit(group[0])

    def groupable(self, cell: Cell) -> bool:
        """Whether the seeds of ``cell`` train as one program here (JAX-native env, a trainer
        with a multi-seed learner, an executor that runs groups)."""
        return (self.executor.groups_seeds and cell.backend == "jax"
                and cell.trainer.make_multi_learner is not None)

    def submit(self, job: Job) -> None:
        for j in job.jobs:
            self.inflight[j.index] = j  # before submit: its lock is released whatever happens
        self.executor.submit(job)

    def prepare(self, index: int, cell: Cell) -> Job | None:
        """Lock and plan one cell: its job, or None when it needs no training (or may not have
        it; reported)."""
        path = self.root / cell.run_dir
        if in_archive(cell, path, self.archive):
            self.result.skipped += 1
            where = f"in the archive {self.archive}"
            self.report(index, "skipped", cell,
                        f"({with_note(where, archive_note(cell, self.archive))})")
            return None
        lock = RunLock.acquire(lock_path(path))
        if lock is None:
            self.result.busy += 1
            self.report(index, "busy", cell,
                        f"(locked by {RunLock.holder(lock_path(path))}; left to it)")
            return None
        plan = plan_run(cell, path)
        if plan.action == "resume":
            remove_temporary_files(path)  # of a run killed mid-write: its lock is ours now
        if plan.action in ("skip", "refuse"):
            lock.release()
            if plan.action == "skip":
                self.result.skipped += 1
                self.report(index, "skipped", cell,
                            f"({with_note('finished earlier', plan.reason)})")
            else:
                self.result.failed.append((cell.run_dir, plan.reason))
                self.report(index, "failed", cell, plan.reason)
            return None
        return Job(index, cell, path, plan.action == "resume", path.with_name(path.name + ".log"),
                   lock)

    def finish(self, job: Job, outcome: Outcome) -> None:
        """Count an ended job (each seed of a group): done / resumed only if it exited cleanly
        and wrote its summary."""
        for member in job.members:
            self.finish_one(member, outcome)
        self.finish_one(job, outcome)

    def finish_one(self, job: Job, outcome: Outcome) -> None:
        self.inflight.pop(job.index, None)
        job.lock.release()
        wall = time.time() - job.started
        why, summary = outcome.error, None
        if outcome.returncode == 0:
            try:
                summary = read_summary(job.path)
            except ScnError as e:
                why = str(e)
        if summary is not None:
            if job.resume:
                self.result.resumed += 1
            else:
                self.result.done += 1
                self._walls.append(wall)
            self.report(job.index, "resumed" if job.resume else "done", job.cell,
                        f"{wall:.0f} s, final {summary.get('final_reward', math.nan):.1f}, "
                        f"average {summary.get('average_episodic_reward', math.nan):.1f}"
                        + (f", {outcome.note}" if outcome.note else "") + self._to_go())
        else:
            why = why or "no summary.json was written"
            self.result.failed.append((job.cell.run_dir, why))
            self.report(job.index, "failed", job.cell, why)
            self.echo(f"{'':>{2 * self._width + 12}}log: {job.log}")

    def _to_go(self) -> str:
        """How many runs are left (some may turn out finished or busy) and, at the mean time of
        the runs trained here so far, about how long they take ``slots`` at a time (a run in
        flight counts with the time it has left at that mean)."""
        left = len(self.pending) + len(self.inflight)
        if not left or not self._walls:
            return ""
        per_run = sum(self._walls) / len(self._walls)
        now = time.time()
        work = len(self.pending) * per_run + sum(max(0.0, per_run - (now - job.started))
                                                 for job in self.inflight.values())
        minutes = work / max(1, self.executor.slots) / 60
        return (f"; {left} to go, about {minutes:.0f} min at {per_run:.0f} s a run, "
                f"{self.executor.slots} at a time")

    def run(self) -> SweepResult:
        """Train until every cell is handled; closes the executor, even on an interrupt."""
        try:
            while self.pending or self.executor.running:
                while self.pending and self.executor.running < self.executor.slots:
                    index, cell = self.pending.popleft()
                    if not self.groupable(cell):
                        self.launch(index, cell)
                        continue
                    same = [(i, c) for i, c in self.pending if c.seedless() == cell.seedless()]
                    for entry in same:
                        self.pending.remove(entry)
                    self.launch_seeds([(index, cell), *same])
                if self.executor.running:
                    self.finish(*self.executor.wait())
        finally:
            self.executor.close()  # on an interrupt: stops the runs still training
            for job in self.inflight.values():
                job.lock.release()
            self.inflight.clear()
        return self.result


def run_sweep(sweep: Sweep, runs_dir: str | os.PathLike, executor: Executor,
              echo: Echo = _echo, archive: str | os.PathLike | None = None) -> SweepResult:
    """Train every cell not yet finished, then write every missing evaluation.

    ``archive``: a results archive (``scn archive``); cells finished there with the same
    settings are skipped, and so are evaluations it holds (the others read its runs).

    Prints one line per run as it ends and a final count; returns the counts (the caller decides
    whether failures are an error: ``SweepResult.raise_for_failures``). Closes ``executor``. The
    manifest is written first (so that an interrupted sweep is described) and again at the end
    with each handled entry's status.
    """
    root = Path(runs_dir).absolute()
    try:
        check_runs_root(root)
    except ScnError:
        executor.close()
        raise
    root.mkdir(parents=True, exist_ok=True)
    RunLock.remove_stale(root)
    write_manifest(sweep, root)
    archive = None if archive is None else Path(archive).absolute()
    scheduler = Scheduler(sweep, root, executor, echo, archive)
    result = scheduler.run()
    evals = run_evaluations(sweep, root, echo, archive)
    result.evals_written, result.evals_skipped = evals.written, evals.skipped
    result.evals_waiting, result.evals_failed = evals.waiting, evals.failed
    status = dict(scheduler.status)
    for output, why in result.evals_failed:
        status[output] = {"status": "failed", "error": why}
    write_manifest(sweep, root, status)
    echo(result.summary_line(sweep.name))
    return result
