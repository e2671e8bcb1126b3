"""The manifest (``sweep.json``): which runs and evaluations a sweep asked for.

With it the report can say what is missing, which runs the sweep saw fail, and how many seeds of
how many expected each table row averages; without it every run found is simply used.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from scn import rundir

if TYPE_CHECKING:
    from scn.experiments.report.load import Inventory, Run

MANIFEST = "sweep.json"


def _read_manifest(inv: Inventory, root: Path) -> tuple[list, list] | None:
    """``(cells, evaluations)`` of ``sweep.json``; None (and a skip entry) when it is corrupt."""
    try:
        doc = json.loads((root / MANIFEST).read_text())
        cells, evaluations = list(doc.get("cells", [])), list(doc.get("evaluations", []))
        for c in cells:
            str(c["path"]), str(c["env_id"]), str(c["algo"]), str(c["policy"]), int(c["seed"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        inv.skipped.append((MANIFEST, f"corrupt manifest, ignored ({type(e).__name__}: {e})"))
        return None
    inv.experiment = doc.get("experiment")
    return cells, evaluations


def _failure(cell: dict) -> str | None:
    """Why the sweep says a cell failed, or None when it does not."""
    if cell.get("error") or cell.get("status") == "failed":
        return str(cell.get("error") or "status failed")
    return None


def _missing_note(root: Path, cell: dict, rel: str) -> str:
    failure = _failure(cell)
    if failure is not None:
        return f"failed: {failure}"
    return f"directory exists without {rundir.CONFIG}" if (root / rel).is_dir() else ""


def _check_run(inv: Inventory, cell: dict, rel: str, run: Run) -> None:
    """A run the manifest names: note a config that differs, take the sweep's failure."""
    if (run.env_id, run.algo, run.policy, run.seed) != (
            str(cell["env_id"]), str(cell["algo"]), str(cell["policy"]), int(cell["seed"])):
        inv.notes.append(f"{rel}: its {rundir.CONFIG} ({run.env_id}, {run.algo}, {run.policy}, "
                         f"seed {run.seed}) differs from the manifest cell; its config is used")
    if run.status == "incomplete" and _failure(cell) is not None:
        run.status, run.reason = "failed", _failure(cell)


def _check_evaluations(inv: Inventory, root: Path, evaluations: list) -> None:
    for e in evaluations:
        try:
            rel = Path(e["path"]).as_posix().strip("/")
        except (KeyError, TypeError):
            inv.notes.append(f"manifest evaluation without a path: {e!r}")
            continue
        if not (root / rel).is_file():
            inv.missing_evals.append({**e, "path": rel})


def apply_manifest(inv: Inventory, root: Path) -> None:
    """Fill ``inv``'s expected seeds, missing runs and evaluations, unlisted runs and notes from
    ``root/sweep.json``, when there is one."""
    if not (root / MANIFEST).is_file():
        return
    manifest = _read_manifest(inv, root)
    if manifest is None:
        return
    cells, evaluations = manifest
    inv.expected = Counter((str(c["env_id"]), str(c["algo"]), str(c["policy"])) for c in cells)
    runs = {r.rel: r for r in inv.runs}
    skipped = {p for p, _ in inv.skipped}
    listed = set()
    for c in cells:
        rel = Path(c["path"]).as_posix().strip("/")
        listed.add(rel)
        if rel in runs:
            _check_run(inv, c, rel, runs[rel])
        elif rel not in skipped:  # a skipped one is listed there with its reason
            inv.missing.append({**c, "path": rel, "note": _missing_note(root, c, rel)})
    inv.unlisted = sorted(r.rel for r in inv.runs if r.rel not in listed)
    _check_evaluations(inv, root, evaluations)
