"""``RUNS/sweep.json``: the manifest of the runs and evaluations a runs directory was asked for.

It is written before anything trains (so an interrupted sweep can be rerun, and a report can list
what is missing) and again at the end with each entry's status. Several experiments may share a
runs directory and their common runs: the manifest is merged, never overwritten.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from scn.errors import ScnError
from scn.experiments.sweep.grid import Sweep
from scn.fileio import atomic_write

MANIFEST = "sweep.json"


def load_manifest(runs_dir: str | os.PathLike) -> Sweep:
    """The sweep described by ``RUNS/sweep.json``."""
    path = Path(runs_dir) / MANIFEST
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise ScnError(f"{runs_dir} has no {MANIFEST}: not a sweep's runs directory") from e
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ScnError(f"{path} is corrupt ({e}); nothing was changed") from e
    try:
        return Sweep.from_json(doc)
    except ScnError as e:  # e.g. a trainer setting this version of scn does not know
        raise ScnError(f"{path}: {e} (another version of scn may have written it; a sweep of "
                       "this version needs its own --out)") from e


def write_manifest(sweep: Sweep, runs_dir: str | os.PathLike,
                   status: Mapping[str, Mapping[str, Any]] | None = None) -> Sweep:
    """Write ``RUNS/sweep.json``, merged with the one already there.

    Cells and evaluations already listed stay, in their order; new ones are appended; a cell with
    the run directory of a listed one replaces it. ``status`` maps a cell's or evaluation's path
    to keys recorded with it (``{"status": "failed", "error": ...}``). Returns the merged sweep.
    """
    path = Path(runs_dir) / MANIFEST
    merged, status = sweep, dict(status or {})
    if path.exists():
        old = load_manifest(runs_dir)
        # keep what earlier sweeps recorded about entries this one does not touch
        raw = json.loads(path.read_text())
        mine = {c.run_dir for c in sweep.cells} | {e.output for e in sweep.evaluations}
        for entry in [*raw.get("cells", ()), *raw.get("evaluations", ())]:
            p = entry.get("path")
            if p not in mine and p not in status:
                kept = {k: entry[k] for k in ("status", "error") if k in entry}
                if kept:
                    status[p] = kept
        name = sweep.name
        if old.name != sweep.name:
            # several experiments may share a runs directory (and their common runs): the
            # manifest names them all; a run both define must have the same settings in both
            clash = [c.run_dir for c in sweep.cells
                     if any(o.run_dir == c.run_dir and o != c for o in old.cells)]
            if clash:
                raise ScnError(f"{runs_dir} holds runs of experiment {old.name!r} with other "
                               f"settings ({', '.join(clash[:3])}): choose another --out")
            names = old.name.split("+")
            name = "+".join(names + [n for n in sweep.name.split("+") if n not in names])
        cells = {c.run_dir: c for c in old.cells}
        cells.update({c.run_dir: c for c in sweep.cells})
        evals = {e.output: e for e in old.evaluations if all(s.run_dir in cells and
                                                              cells[s.run_dir] == s
                                                              for s in e.sources)}
        evals.update({e.output: e for e in sweep.evaluations})
        merged = Sweep(name, tuple(cells.values()), tuple(evals.values()),
                       sweep.description or old.description)
    atomic_write(path, json.dumps(merged.to_json(status), indent=2).encode())
    return merged
