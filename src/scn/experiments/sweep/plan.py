"""``plan_run``: what a sweep does with a cell's run directory, decided from the directory alone;
``preview_sweep``: what a whole sweep would do, for ``--dry-run``.

A sweep may meet anything under its runs directory (a finished run, one killed mid-training, a
run started with other settings, someone's unrelated files), and must never damage what it did
not write: the plan is made before anything is touched, and a directory that is not this cell's
run is refused, not repaired.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from scn.errors import ScnError
from scn.experiments.archive import archived_run
from scn.experiments.sweep.evaluations import source_dir
from scn.experiments.sweep.grid import Cell, Sweep
from scn.rundir import (
    CHECKPOINTS,
    CONFIG,
    SUMMARY,
    RunLock,
    config_diff,
    environment_note,
    is_run_dir,
    last_progress_timesteps,
    lock_path,
    read_config,
)


@dataclass(frozen=True)
class Plan:
    """What to do with a cell's run directory: skip, start, resume, or refuse (with why; a run
    to skip or resume that was made in another environment says so, ``rundir.environment_note``)."""

    action: Literal["skip", "start", "resume", "refuse"]
    reason: str = ""


def plan_run(cell: Cell, path: Path, tidy: bool = True) -> Plan:
    """Decide from the directory alone; never changes anything but an empty leftover dir (and
    not that with ``tidy=False``).

    A run with a matching ``config.json`` and no summary is resumed (the trainer starts it again
    from its first step when it has no checkpoint yet). A setting added after the run was
    started matches when the cell leaves it at its default. The environment (library versions,
    CPU) is no setting: a run made in another one is skipped or resumed all the same, and the
    plan's reason names the differences.
    """
    if not path.exists():
        return Plan("start")
    if not path.is_dir():
        return Plan("refuse", "exists and is not a directory; left as is")
    if not (path / CONFIG).exists():
        entries = list(path.iterdir())
        ckpt = path / CHECKPOINTS
        if entries == [ckpt] and ckpt.is_dir() and not any(ckpt.iterdir()):
            if tidy:
                ckpt.rmdir()  # a run killed between creating its directory and config.json
            entries = []
        if not entries:
            return Plan("start")
        return Plan("refuse", f"holds files but no {CONFIG}: not a run directory; left as is")
    try:
        stored = read_config(path)
    except ScnError as e:
        return Plan("refuse", f"{e}; left as is")
    diff = config_diff(stored, cell.expected_config(), cell.default_config())
    if diff:
        return Plan("refuse", "it was started with other settings (" + ", ".join(diff[:3]) +
                    (", ..." if len(diff) > 3 else "") + "); left as is")
    note = environment_note(stored)
    if (path / SUMMARY).is_file():
        return Plan("skip", note)
    return Plan("resume", note)


def with_note(what: str, note: str) -> str:
    """``what`` and, when there is one, ``; note``."""
    return f"{what}; {note}" if note else what


def archive_note(cell: Cell, archive: Path) -> str:
    """``rundir.environment_note`` of the archive's copy of ``cell``'s run (``in_archive``)."""
    try:
        return environment_note(read_config(archive / cell.run_dir))
    except ScnError:
        return ""


def check_runs_root(root: Path) -> None:
    """A ScnError if ``root`` is a run directory or inside one."""
    inside = next((p for p in (root, *root.parents) if is_run_dir(p)), None)
    if inside is not None:
        raise ScnError(f"{root} is inside the run directory {inside}: a sweep's runs directory "
                       "holds run directories, choose one outside any run")


def in_archive(cell: Cell, path: Path, archive: Path | None) -> bool:
    """Whether the sweep skips ``cell`` for ``archive``: its run is not under the runs directory
    and the archive holds it finished with the same settings."""
    return (archive is not None and not path.exists()
            and archived_run(archive, cell.run_dir, cell.expected_config(),
                             cell.default_config()) is not None)


@dataclass(frozen=True)
class Preview:
    """What ``run_sweep`` would do with one run (``start``, ``resume``, ``skip``, ``busy``,
    ``refuse``) or one evaluation (``write``, ``after training``, ``skip``, ``blocked``)."""

    path: str  # relative to the runs directory
    action: str
    detail: str = ""


def preview_sweep(sweep: Sweep, root: Path, archive: Path | None = None
                  ) -> tuple[list[Preview], list[Preview]]:
    """The runs' and the evaluations' previews, in the sweep's order; reads, never writes.

    As ``run_sweep`` decides at its start: the archive first, then the lock, then ``plan_run``.
    An evaluation whose runs are all finished is written at once, one whose runs train first
    after training, one with a run that is refused or another sweep's is blocked (this sweep
    leaves it for a later one)."""
    check_runs_root(root)
    runs, state = [], {}
    for cell in sweep.cells:
        path = root / cell.run_dir
        holder = RunLock.live_holder(lock_path(path))
        if in_archive(cell, path, archive):
            p = Preview(cell.run_dir, "skip", with_note(f"in the archive {archive}",
                                                        archive_note(cell, archive)))
        elif holder is not None:
            p = Preview(cell.run_dir, "busy", f"locked by {holder}")
        else:
            plan = plan_run(cell, path, tidy=False)
            if plan.action == "skip":
                p = Preview(cell.run_dir, "skip", with_note("finished earlier", plan.reason))
            elif plan.action == "resume":
                logged = last_progress_timesteps(path)
                p = Preview(cell.run_dir, "resume", with_note(
                    f"logged {logged or 0:,} of {cell.total_timesteps:,} steps; resumes from its "
                    "last checkpoint", plan.reason))
            else:
                p = Preview(cell.run_dir, plan.action, plan.reason)
        runs.append(p)
        state[cell.run_dir] = p.action
    evals = []
    for ev in sweep.evaluations:
        if (root / ev.output).exists():
            evals.append(Preview(ev.output, "skip", "written earlier"))
        elif archive is not None and (archive / ev.output).exists():
            evals.append(Preview(ev.output, "skip", f"in the archive {archive}"))
        else:
            pending = [c.run_dir for c in ev.sources
                       if not (source_dir(c, root, archive) / SUMMARY).is_file()]
            stuck = [d for d in pending if state[d] not in ("start", "resume")]
            if stuck:
                evals.append(Preview(ev.output, "blocked", "waits for " + ", ".join(stuck)))
            elif pending:
                evals.append(Preview(ev.output, "after training"))
            else:
                evals.append(Preview(ev.output, "write"))
    return runs, evals
