"""``RunLock``: keeps two sweeps sharing a runs directory from training the same run at once.

An ``flock`` rather than a lock file's mere existence, because the kernel drops it with the last
process holding it: a killed sweep never leaves a stale lock behind, and a lock file found on
disk with no holder is simply taken over.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import secrets
import socket
from pathlib import Path

from scn.errors import ScnError
from scn.rundir import pid_alive


class RunLock:
    """An exclusive, non-blocking ``flock`` on ``RUN_DIR.lock`` (which records the holder's pid,
    host and a random ``token``).

    The kernel releases it when every process holding the file descriptor has exited, so the lock
    of a killed sweep is never stale. ``acquire`` returns None when a live process holds it. The
    token tells a Ray node whether it sees the driver's files: only a node that reads this very
    file finds it there (``ray_executor``).
    """

    def __init__(self, path: Path, fd: int, token: str = ""):
        self.path, self.fd, self.token = path, fd, token

    @classmethod
    def acquire(cls, path: Path) -> RunLock | None:
        path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(10):
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                return None
            # the holder before us may have unlinked the file after we opened it: retry on the
            # file now at ``path`` so that two lockers never hold different inodes
            try:
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                token = secrets.token_hex(8)
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()} {socket.gethostname()} {token}\n".encode())
                return cls(path, fd, token)
            os.close(fd)
        raise ScnError(f"could not take the lock {path}")

    @staticmethod
    def holder(path: Path) -> str:
        """Who holds it, as written by the holder (``PID HOST``), for messages."""
        try:
            return " ".join(path.read_text().split()[:2]) or "another process"
        except OSError:
            return "another process"

    @staticmethod
    def live_holder(path: Path) -> str | None:
        """Who holds it (``PID HOST``) if a live process may, else None; read-only, so that a
        preview never competes with a sweep for the lock. A holder on another host counts as
        live (its pid cannot be checked from here)."""
        try:
            words = path.read_text().split()
        except FileNotFoundError:
            return None
        except OSError:
            return "another process"
        if not words:
            return "another process"  # being taken: the holder writes its line after the flock
        pid, host = words[0], words[1] if len(words) > 1 else ""
        if host == socket.gethostname() and pid.isdigit() and not pid_alive(int(pid)):
            return None
        return " ".join(words[:2])

    @property
    def held(self) -> bool:
        return self.fd >= 0

    @classmethod
    def remove_stale(cls, root: Path) -> int:
        """Delete every ``*.lock`` under ``root`` that no live process holds; returns how many.

        A killed sweep's lock files are harmless (the next sweep takes them over) but would stay
        on disk for runs no later sweep touches."""
        removed = 0
        for path in root.rglob("*.lock"):
            lock = cls.acquire(path)
            if lock is not None:
                lock.release()  # unlinks it
                removed += 1
        return removed

    def release(self) -> None:
        if self.fd < 0:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self.fd)
        self.fd = -1
