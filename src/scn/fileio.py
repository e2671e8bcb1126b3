"""Atomic file writes, checksummed msgpack documents, and the fault-injection hook of the tests.

``atomic_write``: a reader sees the old file or the new one, never a torn one.

``dump_checked`` / ``load_checked``: a msgpack document (a dict) with one more entry, ``sha256``,
the hex digest of the msgpack of the rest, so that a flipped byte is refused on load instead of
read as other numbers. A document without it (written before checksums) loads as unverified.

``SCN_FAULT_KILL=NAME:N`` (set only by the tests, read once at import): the process SIGKILLs
itself in the middle of its N-th write of a file called NAME (``atomic_write``, or a run
directory's CSV append via ``fault_point``), after writing half of the data. Unset, it costs one
test of a module constant per write.
"""

from __future__ import annotations

import hashlib
import os
import signal
import tempfile
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

FAULT = os.environ.get("SCN_FAULT_KILL") or None
"""``NAME:N`` while a test injects a fault, else None."""
_writes: dict[str, int] = {}
CHECKSUM = "sha256"


def fault_point(name: str, write_part: Callable[[], Any]) -> None:
    """The ``SCN_FAULT_KILL`` hook; call it (only when ``FAULT`` is set) just before writing
    ``name``: at the N-th write it calls ``write_part`` (write half, flush) and SIGKILLs us."""
    target, _, n = FAULT.rpartition(":")
    if name != target:
        return
    _writes[name] = _writes.get(name, 0) + 1
    if _writes[name] == int(n):
        write_part()
        os.kill(os.getpid(), signal.SIGKILL)


def atomic_write(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to a temp file beside ``path``, fsync it, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            if FAULT is not None:
                fault_point(path.name, lambda: (f.write(data[:len(data) // 2]), f.flush()))
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ChecksumError(ValueError):
    """A checked document whose content does not match its checksum."""


def _digest(doc: dict) -> str:
    from flax import serialization

    return hashlib.sha256(serialization.msgpack_serialize(doc)).hexdigest()


def dump_checked(doc: dict[str, Any]) -> bytes:
    """msgpack of ``doc`` plus its ``sha256`` entry (``doc`` itself is not changed)."""
    from flax import serialization

    return serialization.msgpack_serialize({**doc, CHECKSUM: _digest(doc)})


def load_checked(data: bytes, keys: Collection[str]) -> tuple[dict[str, Any], bool]:
    """``(document without its checksum, whether it had one)`` of ``dump_checked``'s bytes.

    ``keys``: the document's known entries. One without a checksum must have no others (a
    flipped byte in the name ``sha256`` must not pass as an old, unverified file).

    Raises:
        ChecksumError: the content does not match the checksum, or unknown entries.
        ValueError: not a document (or whatever msgpack raises for bytes that do not parse).
    """
    from flax import serialization

    doc = serialization.msgpack_restore(data)
    if not isinstance(doc, dict):
        raise ValueError("not a msgpack document")
    if CHECKSUM not in doc:
        unknown = sorted(map(str, set(doc) - set(keys)))
        if unknown:
            raise ChecksumError(f"no checksum and unknown entries {', '.join(unknown)}")
        return doc, False
    stored = doc.pop(CHECKSUM)
    if stored != _digest(doc):
        raise ChecksumError("its sha256 does not match its content")
    return doc, True
