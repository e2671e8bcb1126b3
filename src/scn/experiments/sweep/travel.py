"""Runs that travel: a run directory shipped between a Ray node's scratch disk and the driver.

On a cluster without a shared file system, a Ray task trains into a node-local scratch directory
and sends the run back to the driver in pieces, through Ray's object store: a ``Shipment`` each
time the run writes a new checkpoint, and one when the training process exits. Each shipment holds
the files that changed since the previous one (a gzip tar: ``snapshot``) and the bytes appended to
the training process's output since then; the driver writes them into the runs directory
(``install``) and appends the output to the run's log. A node that dies therefore costs at most
one checkpoint interval: the driver holds the last checkpoint and the logs up to it, which is all
a resume needs, and ships them (``pack``) to whichever node resumes the run.

Consistency without a directory-wide transaction: a run directory is resumable whenever each of
its checkpoints is intact and its CSVs are at least as long as the offsets the checkpoints record
(resume cuts them back). So ``snapshot`` reads the checkpoints before the logs (logs written after
a checkpoint are only longer), and ``install`` writes the logs first, then the checkpoints oldest
first, then ``policy.scn`` and ``summary.json`` last (a run is finished once its summary exists),
each file atomically (``scn.fileio.atomic_write``). A run the driver has never seen is built in a
temporary sibling and renamed into place, as ``scn.rundir.RunDir`` creates runs.
"""

from __future__ import annotations

import io
import os
import shutil
import stat
import tarfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from scn.errors import ScnError
from scn.fileio import atomic_write
from scn.rundir import CHECKPOINTS, CONFIG, POLICY, SUMMARY

FileStat = tuple[int, int, int]
"""``(size, mtime_ns, inode)``: a file counts as changed when any of them differs."""

# install order of the checkpoints: the newest last (see the module docstring)
_CKPT_ORDER = ("latest-2.ckpt", "latest-1.ckpt", "latest.ckpt", "final.ckpt")


@dataclass(frozen=True)
class Shipment:
    """What a Ray task sends the driver about its run (pickled through the object store).

    ``archive``: ``snapshot`` bytes (files changed since the previous shipment; may be empty).
    ``log``: the training process's output appended since the previous shipment.
    ``final``: the training process has exited, with ``returncode`` and ``error`` (its
    ``scn: error:`` line, or why it failed; empty on success). ``where``: the node, for messages.
    ``pack_s``: seconds the node spent making the archive.
    """

    archive: bytes
    log: bytes
    final: bool = False
    returncode: int = 0
    error: str = ""
    where: str = ""
    pack_s: float = 0.0


def _ckpt_rank(rel: str) -> int:
    name = PurePosixPath(rel).name
    return _CKPT_ORDER.index(name) if name in _CKPT_ORDER else len(_CKPT_ORDER)


def _read_rank(rel: str) -> tuple[int, int]:
    """Snapshot order: checkpoints (newest first, before any rotation moves them), then logs."""
    if rel.startswith(f"{CHECKPOINTS}/"):
        return 0, -_ckpt_rank(rel)
    return (2, 0) if rel in (POLICY, SUMMARY) else (1, 0)


def _install_rank(rel: str) -> tuple[int, int]:
    """Install order: config and logs, checkpoints oldest first, then policy, then summary."""
    if rel.startswith(f"{CHECKPOINTS}/"):
        return 1, _ckpt_rank(rel)
    return {POLICY: (2, 0), SUMMARY: (3, 0)}.get(rel, (0, 0))


def run_files(run: Path) -> list[str]:
    """The run's files, relative POSIX paths; hidden ones (atomic writes in flight) left out."""
    if not run.is_dir():
        return []
    out = []
    for path in run.rglob("*"):
        rel = path.relative_to(run)
        if any(part.startswith(".") for part in rel.parts) or not path.is_file():
            continue
        out.append(rel.as_posix())
    return out


def snapshot(run: Path, shipped: dict[str, FileStat] | None = None) -> bytes:
    """A gzip tar of the files of ``run`` that changed since ``shipped`` (all when None).

    ``shipped`` maps relative paths to the ``FileStat`` last shipped and is updated in place, so
    consecutive calls send each version of a file once. A file that is one already shipped under
    another name (a checkpoint rotation renames latest.ckpt to latest-1.ckpt) goes as a tar hard
    link to that name, not as its bytes. Each file's stat is taken on the open file, so a file
    replaced while it is read is simply sent again next time. Empty bytes when nothing changed.
    """
    shipped = {} if shipped is None else shipped
    by_stat = {key: rel for rel, key in shipped.items()}
    buf = io.BytesIO()
    count = 0
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=6) as tar:
        for rel in sorted(run_files(run), key=lambda r: (*_read_rank(r), r)):
            try:
                with open(run / rel, "rb") as f:
                    st = os.fstat(f.fileno())
                    key = (st.st_size, st.st_mtime_ns, st.st_ino)
                    if shipped.get(rel) == key:
                        continue
                    info = tarfile.TarInfo(rel)
                    info.mode, info.mtime = stat.S_IMODE(st.st_mode), st.st_mtime
                    if key in by_stat:
                        info.type, info.linkname = tarfile.LNKTYPE, by_stat[key]
                        tar.addfile(info)
                    else:
                        data = f.read()
                        info.size = len(data)
                        tar.addfile(info, io.BytesIO(data))
            except FileNotFoundError:  # renamed away meanwhile (a checkpoint rotation)
                continue
            shipped[rel] = key
            count += 1
    return buf.getvalue() if count else b""


def mark_shipped(run: Path) -> dict[str, FileStat]:
    """The ``shipped`` map of a run as it is now (a resumed run's files need not go back)."""
    out = {}
    for rel in run_files(run):
        st = os.stat(run / rel)
        out[rel] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def pack(run: Path) -> bytes:
    """Every file of a run directory, to ship it to the node that resumes it."""
    return snapshot(run)


def _safe(name: str) -> str:
    rel = PurePosixPath(name)
    if rel.is_absolute() or ".." in rel.parts or not rel.parts:
        raise ScnError(f"a shipped run holds {name!r}, which is not a file inside the run "
                       "directory")
    return rel.as_posix()


def read_archive(archive: bytes, base: Path | None = None) -> list[tuple[str, int, bytes]]:
    """``(relative path, mode, content)`` of each file of a ``snapshot``.

    A hard link member is the content of the file it names in ``base`` as it is now, before any
    of the archive is written (a rotation's source is overwritten by the same shipment). Only
    regular files and links under relative paths without ``..`` are accepted: the archive comes
    from another machine and must not read or write outside the run directory.
    """
    if not archive:
        return []
    out = []
    try:
        with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
            for member in tar:
                rel = _safe(member.name)
                if member.islnk():
                    source = _safe(member.linkname)
                    try:
                        data = (base / source).read_bytes() if base is not None else None
                    except OSError:
                        data = None
                    if data is None:
                        raise ScnError(f"a shipped run refers to {source}, which the run "
                                       "directory here does not hold")
                elif member.isfile():
                    f = tar.extractfile(member)
                    data = f.read() if f else b""
                else:
                    raise ScnError(f"a shipped run holds {member.name!r}, which is not a file "
                                   "inside the run directory")
                out.append((rel, member.mode & 0o777, data))
    except (tarfile.TarError, EOFError, zlib.error, OSError) as e:
        raise ScnError(f"a shipped run is not a readable archive ({e})") from e
    return out


def _write(path: Path, mode: int, data: bytes) -> None:
    atomic_write(path, data)
    os.chmod(path, mode)


def install(run: Path, archive: bytes) -> int:
    """Write a ``snapshot`` into the run directory ``run``; returns the number of files.

    A run directory that does not exist yet (or is empty) is built in a temporary sibling and
    renamed into place, with its ``config.json``; an existing one gets the files one by one in the
    order of the module docstring, so a kill at any point leaves it resumable.
    """
    files = read_archive(archive, run)
    if not files:
        return 0
    fresh = not run.exists() or (run.is_dir() and not any(run.iterdir()))
    if fresh and any(rel == CONFIG for rel, _, _ in files):
        run.parent.mkdir(parents=True, exist_ok=True)
        tmp = run.with_name(f".{run.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            (tmp / CHECKPOINTS).mkdir(parents=True)
            for rel, mode, data in files:
                _write(tmp / rel, mode, data)
            os.rename(tmp, run)  # POSIX: replaces an empty directory, refuses another
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return len(files)
    for rel, mode, data in sorted(files, key=lambda f: (*_install_rank(f[0]), f[0])):
        _write(run / rel, mode, data)
    return len(files)


def unpack(archive: bytes, run: Path) -> None:
    """Extract a ``pack`` into the new directory ``run`` (a node's scratch copy of the run)."""
    run.mkdir(parents=True)
    (run / CHECKPOINTS).mkdir()
    for rel, mode, data in read_archive(archive):
        path = run / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        os.chmod(path, mode)
