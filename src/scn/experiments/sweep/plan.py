"""``plan_run``: what a sweep does with a cell's run directory, decided from the directory alone.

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
from scn.experiments.sweep.grid import Cell
from scn.rundir import CHECKPOINTS, CONFIG, SUMMARY, config_diff, read_config


@dataclass(frozen=True)
class Plan:
    """What to do with a cell's run directory: skip, start, resume, or refuse (with why)."""

    action: Literal["skip", "start", "resume", "refuse"]
    reason: str = ""


def plan_run(cell: Cell, path: Path) -> Plan:
    """Decide from the directory alone; never changes anything but an empty leftover dir.

    A run with a matching ``config.json`` and no summary is resumed (the trainer starts it again
    from its first step when it has no checkpoint yet). A setting added after the run was
    started matches when the cell leaves it at its default.
    """
    if not path.exists():
        return Plan("start")
    if not path.is_dir():
        return Plan("refuse", "exists and is not a directory; left as is")
    if not (path / CONFIG).exists():
        entries = list(path.iterdir())
        ckpt = path / CHECKPOINTS
        if entries == [ckpt] and ckpt.is_dir() and not any(ckpt.iterdir()):
            ckpt.rmdir()  # a run killed between creating its directory and writing config.json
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
    if (path / SUMMARY).is_file():
        return Plan("skip")
    return Plan("resume")
