"""The results archive: finished runs kept compactly, to outlive the machine they ran on.

``archive_runs(RUNS_DIR, DEST)`` (``scn archive``) copies, for each finished run directory under
``RUNS_DIR``, its ``config.json``, ``summary.json`` and ``policy.scn`` and its two logs gzipped
(``episodes.csv.gz``, ``progress.csv.gz``; a few tens of kB per run) to the same relative path
under ``DEST``, with the evaluation JSONs under ``evals/`` and the sweep manifest (``sweep.json``,
merged with one already there). Checkpoints, TensorBoard files and the sweep's per-run logs stay
behind, and so do the films of ``scn train --capture-video`` (``videos/``) unless asked for
(``with_videos``: added to a run archived without them, never replacing one). ``scn.rundir``'s
readers take the gzipped logs, so ``scn report DEST`` reads an archive exactly as it reads a
runs directory, and ``scn sweep --archive DEST`` skips the cells already in it
(``archived_run``).

Archiving is idempotent: the gzip streams carry no timestamp, so a run archived twice gives the
same bytes. A run already in the archive with different contents is never overwritten: the whole
archive step is refused, naming it, before anything is written.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from scn import rundir
from scn.errors import ScnError
from scn.fileio import atomic_write

MANIFEST = "sweep.json"
EVALS = "evals"
KEPT = (rundir.CONFIG, rundir.SUMMARY, rundir.POLICY)
COMPRESSED = (rundir.EPISODES, rundir.PROGRESS)


@dataclass
class ArchiveResult:
    """What one ``archive_runs`` did, counted by run directory / evaluation file."""

    added: list[str] = field(default_factory=list)
    unchanged: int = 0
    unfinished: list[str] = field(default_factory=list)  # run directories left out
    evals_added: int = 0
    evals_unchanged: int = 0
    videos_added: int = 0  # with_videos: films added to runs archived before

    def summary_line(self, dest: Path) -> str:
        videos = f"; {self.videos_added} video(s) added" if self.videos_added else ""
        return (f"archive {dest}: {len(self.added)} run(s) added, {self.unchanged} already "
                f"there, {len(self.unfinished)} unfinished left out; {self.evals_added} "
                f"evaluation(s) added, {self.evals_unchanged} already there{videos}")


def run_dirs(root: Path) -> Iterator[Path]:
    """Run directories under ``root`` (not below another run, not hidden, not ``evals/``)."""
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        dirnames[:] = sorted(n for n in dirnames if not n.startswith(".")
                             and not (d == root and n == EVALS))
        if rundir.CONFIG in filenames:
            dirnames[:] = []
            yield d


def _finished(d: Path) -> bool:
    try:
        summary = rundir.read_summary(d)
    except ScnError:
        return False
    return summary is not None and summary.get("status", "finished") == "finished"


def _compressed(path: Path) -> bytes:
    return gzip.compress(path.read_bytes(), compresslevel=9, mtime=0)


def archived_files(d: Path) -> dict[str, bytes]:
    """The archive's files of the finished run directory ``d``: name -> bytes."""
    files = {name: (d / name).read_bytes() for name in KEPT if (d / name).is_file()}
    for name in COMPRESSED:
        if (d / name).is_file():
            files[name + rundir.ARCHIVED] = _compressed(d / name)
        elif (d / (name + rundir.ARCHIVED)).is_file():  # archiving an archive
            files[name + rundir.ARCHIVED] = (d / (name + rundir.ARCHIVED)).read_bytes()
    return files


def videos(d: Path) -> dict[str, bytes]:
    """The films of run directory ``d`` (``videos/NAME``) -> bytes."""
    folder = d / rundir.VIDEOS
    if not folder.is_dir():
        return {}
    return {f"{rundir.VIDEOS}/{p.name}": p.read_bytes() for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.startswith(".")}


def _same(target: Path, files: dict[str, bytes]) -> bool:
    """Whether ``target`` already holds exactly ``files`` (the names it has must match)."""
    return all((target / n).is_file() and (target / n).read_bytes() == b for n, b in
               files.items()) and {p.name for p in target.iterdir() if p.is_file()} <= set(files)


def _merge_manifests(old: dict, new: dict) -> dict:
    """Cells and evaluations of both, by path (the newer entry wins); the experiment names of
    both, in the order they were archived (``"scn-vs-mlp+robustness"``, as a runs directory
    shared by several sets names them), so that a report on the archive says what it holds."""
    merged = dict(old)
    for key in ("cells", "evaluations"):
        by_path = {e["path"]: e for e in old.get(key, [])}
        by_path.update({e["path"]: e for e in new.get(key, [])})
        merged[key] = [by_path[p] for p in sorted(by_path)]
    names = [n for doc in (old, new) for n in (doc.get("experiment") or "").split("+") if n]
    if names:
        merged["experiment"] = "+".join(dict.fromkeys(names))
    return merged


def _read_manifest(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict):
            raise ValueError("not a JSON object")
        return doc
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ScnError(f"{path} is corrupt ({type(e).__name__}: {e}); fix or remove it") from e


def archive_runs(runs_dir: str | os.PathLike, dest: str | os.PathLike,
                 with_videos: bool = False) -> ArchiveResult:
    """Add every finished run (and evaluation, and the manifest) of ``runs_dir`` to ``dest``;
    ``with_videos``: each run's ``videos/`` too.

    Raises:
        ScnError: ``runs_dir`` is not a directory, ``dest`` is inside a run directory or is
            ``runs_dir``, or a run / evaluation already archived differs (nothing is written).
    """
    src, dest = Path(runs_dir), Path(dest)
    if not src.is_dir():
        raise ScnError(f"runs directory {src} does not exist or is not a directory")
    if dest.resolve() == src.resolve():
        raise ScnError(f"the archive needs its own folder, not the runs directory {src}")
    inside = next((p for p in (dest.resolve(), *dest.resolve().parents) if rundir.is_run_dir(p)),
                  None)
    if inside is not None:
        raise ScnError(f"{dest} is inside the run directory {inside}: choose another archive")
    result, plan, conflicts, late = ArchiveResult(), [], [], []
    for d in run_dirs(src):
        rel = d.relative_to(src).as_posix()
        if not _finished(d):
            result.unfinished.append(rel)
            continue
        files, target = archived_files(d), dest / rel
        films = videos(d) if with_videos else {}
        if target.exists():
            if not _same(target, files):
                conflicts.append(rel)
                continue
            new = {n: b for n, b in films.items() if not (target / n).is_file()}
            conflicts += [f"{rel}/{n}" for n, b in films.items()
                          if n not in new and (target / n).read_bytes() != b]
            if new:
                late.append((target, new))
            else:
                result.unchanged += 1
            continue
        plan.append((rel, {**files, **films}))
    evals = []
    for path in sorted((src / EVALS).rglob("*.json")) if (src / EVALS).is_dir() else []:
        rel = path.relative_to(src).as_posix()
        data, target = path.read_bytes(), dest / rel
        if target.is_file():
            if target.read_bytes() == data:
                result.evals_unchanged += 1
            else:
                conflicts.append(rel)
            continue
        evals.append((rel, data))
    new_manifest = _read_manifest(src / MANIFEST)
    old_manifest = _read_manifest(dest / MANIFEST)
    if conflicts:
        raise ScnError(f"{dest / conflicts[0]} is already archived with other contents "
                       f"({len(conflicts)} such); nothing was written: archive into another "
                       "folder, or remove the old entry if it is obsolete")
    for rel, files in plan:
        _write_run(dest / rel, files)
        result.added.append(rel)
    for target, films in late:
        for name, data in films.items():
            atomic_write(target / name, data)
        result.videos_added += len(films)
    for rel, data in evals:
        atomic_write(dest / rel, data)
        result.evals_added += 1
    if new_manifest is not None:
        doc = new_manifest if old_manifest is None else _merge_manifests(old_manifest,
                                                                          new_manifest)
        atomic_write(dest / MANIFEST, (json.dumps(doc, indent=2) + "\n").encode())
    return result


def _write_run(target: Path, files: dict[str, bytes]) -> None:
    """Write a run's files into a hidden temporary folder beside ``target``, then rename it: a
    killed archive step leaves no half-archived run (readers skip hidden folders)."""
    tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, data in files.items():
        atomic_write(tmp / name, data)
    os.replace(tmp, target)


def archived_run(archive: Path, run_dir: str, expected_config: dict,
                 default_config: dict | None = None) -> Path | None:
    """The archive's copy of a cell's run, if it is there, finished, with the same settings
    (a setting added since, left at its default, is the same: ``rundir.config_diff``)."""
    path = Path(archive) / run_dir
    if not _finished(path):
        return None
    try:
        stored = rundir.read_config(path)
    except ScnError:
        return None
    return None if rundir.config_diff(stored, expected_config, default_config) else path
