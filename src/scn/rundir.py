"""The run directory: the unit of record of every training run, its writer and its reader.

```
DIR/
  config.json      everything needed to rerun it, plus package version, git commit and the
                   environment it ran in (scn.provenance: library versions, CPU, XLA target)
  progress.csv     one row per iteration
  episodes.csv     every finished training episode: timesteps, return, length
  checkpoints/     latest.ckpt (every N iterations), latest-1.ckpt and latest-2.ckpt (the two
                   before it) and final.ckpt (the last one, once the run is done)
  policy.scn       the trained policy (scn.policies.load_policy), written at the end
  summary.json     written last: average episodic reward, final reward (last 100), wall, SPS
  events.*         TensorBoard (EventLog)
```

Beside it, ``DIR.lock`` exists while a process writes the run (``RunLock``, an ``flock``): one
writer at a time, whether ``scn train`` or a sweep; a second one is refused, naming the holder.

A directory that exists is never overwritten: ``resume=True`` continues it from its last checkpoint
(CSV rows and TensorBoard events written after that checkpoint are dropped, so a resumed run's logs
equal an uninterrupted run's), anything else is refused.

A kill at any instant leaves nothing or a resumable directory. The directory is built under a
temporary sibling (``.NAME.tmp-PID``, removed by the next start once PID is dead) and renamed into
place with its config.json and checkpoints/. Every file is written atomically
(``scn.fileio.atomic_write``); a checkpoint is a checksummed msgpack document
(``scn.fileio.dump_checked``: ``{"format", "version", "timesteps", "logs", "log_sha256",
"state", "sha256"}``, ``logs`` being the CSV sizes to cut back to and ``log_sha256`` the digests
of those bytes). Before each one is written, latest.ckpt becomes latest-1.ckpt and latest-1.ckpt
latest-2.ckpt (renames), so the newest of the files present is always the most recent. Resume
takes the first of latest, final, latest-1, latest-2 that is intact and whose logs still begin
with the bytes it counts (``log_damage``): any other is reported on stderr and skipped; with none
left it refuses and changes nothing. So the summary, computed from episodes.csv, is computed from
verified logs only. Checkpoints without a checksum (written before checksums) are accepted
unverified; those without ``log_sha256`` (before the digests) have their logs checked only for
what the bytes show (``log_damage`` says what).

Every module that reads runs does it through the readers at the end of this module
(``read_config``, ``read_summary``, ``read_episodes``, ...), and every run path comes from
``run_path``: the file names and the layout have this one owner.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import gzip
import hashlib
import io
import json
import math
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

import scn
from scn import fileio, provenance
from scn.errors import ScnError
from scn.fileio import atomic_write, dump_checked, load_checked

CONFIG = "config.json"
PROGRESS = "progress.csv"
EPISODES = "episodes.csv"
SUMMARY = "summary.json"
POLICY = "policy.scn"
CHECKPOINTS = "checkpoints"
VIDEOS = "videos"  # scn train --capture-video's films (scn.render.capture)
CKPT_FORMAT = "scn-checkpoint"
CKPT_KEYS = ("format", "version", "timesteps", "logs", "state")
"""A checkpoint's entries in version 1; version 2 adds ``log_sha256`` (``log_damage``)."""
CKPT_VERSION = 2
LOGS = (PROGRESS, EPISODES)
KEEP = 3
"""Checkpoints kept: latest.ckpt and the KEEP - 1 before it (latest-1.ckpt, ...)."""
EPISODE_FIELDS = ("timesteps", "return", "length")
# config keys that may differ between the original run and its resumption: the code and the
# environment (``environment_note`` reports the latter)
_VOLATILE = ("scn_version", "git_commit", provenance.KEY, provenance.RESUMED)


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, cwd=Path(__file__).parent)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def config_diff(stored: dict, expected: dict, defaults: dict | None = None) -> list[str]:
    """``key: A there, B now`` for each differing key of two run configs (version keys aside).

    ``defaults``: a config of the same layout with every trainer setting at its default; a key
    the stored run predates (a setting added later) is then no difference when the expected
    value is its default, which by convention keeps the earlier behaviour.
    """
    old, new = _flatten(stored), _flatten(expected)
    base = _flatten(defaults or {})
    keys = sorted(k for k in set(old) | set(new) if k.split(".")[0] not in _VOLATILE
                  and old.get(k) != new.get(k)
                  and not (k not in old and k in base and base[k] == new.get(k)))
    return [f"{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in keys]


def environment_note(stored: dict, current: dict | None = None) -> str:
    """``another environment (mujoco 4.0.1 there, 4.2.0 now, ...)`` when the environment
    recorded in the run config ``stored`` differs from ``current`` (this process's by default);
    empty when they agree or the run predates the record. Not a settings difference
    (``config_diff``), but worth saying wherever a run is resumed or reused."""
    diff = provenance.environment_diff(stored.get(provenance.KEY),
                                       current or provenance.environment())
    return f"another environment ({', '.join(diff)})" if diff else ""


def episode_stats(returns: list[float]) -> dict[str, float]:
    """The paper's metrics: average over all episodes, final = mean of the last 100."""
    if not returns:
        return {"average_episodic_reward": math.nan, "final_reward": math.nan}
    return {"average_episodic_reward": float(np.mean(returns)),
            "final_reward": float(np.mean(returns[-100:]))}


class EventLog:
    """TensorBoard scalars, written synchronously: one event per call, all its scalars in it.

    tensorboardX's ``SummaryWriter`` sends every scalar through a multiprocessing queue to a writer
    thread, which costs a large share of a short PPO iteration; one synchronous write per call
    is far cheaper (``benchmarks/train_loop_overheads.py``, docs/benchmarks.md).
    ``purge_step`` is TensorBoard's convention for a resumed run: its events from that step on
    are dropped from view.
    """

    def __init__(self, directory: Path, purge_step: int | None = None):
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto import event_pb2, summary_pb2

        self._event, self._summary = event_pb2.Event, summary_pb2.Summary
        # File names carry the second and the host: a resumption within the same second as the
        # run it continues gets a suffix instead of truncating that run's file.
        taken = len(list(directory.glob(f"events.out.tfevents.{str(time.time())[:10]}.*")))
        self._writer = EventsWriter(str(directory / "events"), f".{taken}" if taken else "")
        if purge_step is not None:
            self._writer.write_event(self._event(
                step=purge_step, wall_time=time.time(),
                session_log=event_pb2.SessionLog(status=event_pb2.SessionLog.START)))

    def scalars(self, values: dict[str, float], step: int) -> None:
        value = [self._summary.Value(tag=k, simple_value=float(v)) for k, v in values.items()]
        self._writer.write_event(self._event(step=int(step), wall_time=time.time(),
                                             summary=self._summary(value=value)))

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class RunDir:
    """Create or resume a run directory and write its logs, checkpoints and summary.

    Args:
        path: the run directory.
        config: JSON-serialisable run configuration (written to config.json; on resume it must
            equal the stored one).
        resume: continue an existing directory instead of creating a new one.
    """

    def __init__(self, path: str | os.PathLike, config: dict[str, Any], resume: bool = False):
        self.path = Path(path)
        self.config = {**config, "scn_version": scn.__version__, "git_commit": git_commit(),
                       provenance.KEY: provenance.environment()}
        self.ckpt_dir = self.path / CHECKPOINTS
        self.latest = self.ckpt_dir / "latest.ckpt"
        self.older = [self.ckpt_dir / f"latest-{i}.ckpt" for i in range(1, KEEP)]
        self.episode_returns: list[float] = []
        self._files: dict[str, io.BufferedWriter] = {}
        self._sha: dict[str, Any] = {}  # log name -> sha256 of every byte it holds
        self._progress_fields: list[str] | None = None
        self.tb = None
        self._lock: RunLock | None = None
        if resume:
            self._check_resumable()
        self._take_lock()
        try:
            if not resume:
                self._create()
            elif not self.finished:
                self._note_environment()
        except BaseException:
            self.close()
            raise

    # -- creation and resumption -------------------------------------------------------------
    def _take_lock(self) -> None:
        """One writer at a time: a second ``scn train``, or one on a run a sweep trains, is
        refused before it writes anything. The lock is the sweep's own (``RunLock``)."""
        path = lock_path(self.path)
        if RunLock.held_for_this_process(path):
            return
        self._lock = RunLock.acquire(path)
        if self._lock is None:
            raise ScnError(f"{self.path} is being written by {RunLock.holder(path)} (the holder "
                           f"of {path}); nothing was written: wait until it ends, or stop it")

    def _create(self) -> None:
        exists = ScnError(f"run directory {self.path} already exists; resume it (scn train "
                          "--resume) or choose another directory")
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise exists
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_builds(self.path)
        tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            (tmp / CHECKPOINTS).mkdir(parents=True)
            atomic_write(tmp / CONFIG, json.dumps(self.config, indent=2, sort_keys=True).encode())
            os.rename(tmp, self.path)  # POSIX: replaces an empty directory, refuses another
        except OSError as e:
            shutil.rmtree(tmp, ignore_errors=True)
            if self.path.is_dir() and any(self.path.iterdir()):  # created meanwhile
                raise exists from e
            raise

    def _check_resumable(self) -> None:
        cfg_path = self.path / CONFIG
        if not cfg_path.is_file():
            raise ScnError(f"cannot resume {self.path}: it is not a run directory (no config.json)")
        try:
            stored = json.loads(cfg_path.read_text())
        except json.JSONDecodeError as e:
            raise ScnError(f"cannot resume {self.path}: config.json is corrupt ({e})") from e
        diff = config_diff(stored, self.config)
        if diff:
            raise ScnError(f"cannot resume {self.path}: it was started with other settings "
                           f"({', '.join(diff[:4])})")

    def _note_environment(self) -> None:
        """Resuming in another environment than the run's: say so on stderr, and add this one
        to config.json's ``resumed_environments`` (once), so that the record holds every
        environment that computed part of the run. Under the writer lock."""
        stored = read_config(self.path)
        note = environment_note(stored, self.config[provenance.KEY])
        if not note:
            return
        print(f"scn: warning: resuming {self.path} in {note}", file=sys.stderr)
        resumed = stored.get(provenance.RESUMED) or []
        if self.config[provenance.KEY] not in resumed:
            stored = {**stored, provenance.RESUMED: [*resumed, self.config[provenance.KEY]]}
            atomic_write(self.path / CONFIG, json.dumps(stored, indent=2, sort_keys=True).encode())

    @property
    def finished(self) -> bool:
        return (self.path / SUMMARY).is_file()

    # -- logs --------------------------------------------------------------------------------
    def open_logs(self, checkpoint: dict | None) -> None:
        """Open CSVs and TensorBoard; on resume, cut them back to the checkpoint's state.

        The logs are checked against the checkpoint first (``log_damage``; ``load_checkpoint``
        picks one they match): a damaged log is refused, never padded or read as it is.
        """
        prefixes = {}
        for name in LOGS:
            data = _read_bytes(self.path / name)
            damage = log_damage(checkpoint, name, data)
            if damage is not None:
                raise ScnError(f"cannot resume {self.path}: {damage}; nothing was changed")
            prefixes[name] = (data or b"")[:_log_size(checkpoint, name)]
        try:
            rows = {name: _parse_log(name, prefixes[name]) for name in LOGS}
        except ValueError as e:
            raise ScnError(f"cannot resume {self.path}: {e}; nothing was changed") from e
        for tmp in [*self.path.glob(".*.tmp"), *self.ckpt_dir.glob(".*.tmp")]:
            tmp.unlink()  # atomic_write's, left by a process killed while writing
        for name in LOGS:
            path = self.path / name
            if path.exists():
                with open(path, "r+b") as f:
                    f.truncate(len(prefixes[name]))
            self._files[name] = open(path, "ab")  # noqa: SIM115 (closed in close())
            self._sha[name] = hashlib.sha256(prefixes[name])
        if not rows[EPISODES]:
            self._append(EPISODES, [EPISODE_FIELDS])
        else:
            at = rows[EPISODES][0].index("return")
            self.episode_returns = [float(r[at]) for r in rows[EPISODES][1:]]
        if rows[PROGRESS]:
            self._progress_fields = rows[PROGRESS][0]
        self.tb = EventLog(self.path, None if checkpoint is None else int(checkpoint["timesteps"]))

    def log_episodes(self, rows: list[tuple[int, float, int]]) -> None:
        """``(global timesteps at episode end, return, length)`` per finished episode.

        episodes.csv gets every episode; TensorBoard the mean return and length of the batch (one
        iteration's or generation's episodes), at the step of the last one.
        """
        if not rows:
            return
        self._append(EPISODES, [(step, repr(float(ret)), length) for step, ret, length in rows])
        self.episode_returns.extend(float(ret) for _, ret, _ in rows)
        steps, returns, lengths = zip(*rows, strict=True)
        self.tb.scalars({"charts/episodic_return": np.mean(returns),
                         "charts/episodic_length": np.mean(lengths)}, max(steps))

    def log_progress(self, row: dict[str, Any], scalars: dict[str, float], step: int) -> None:
        """One ``progress.csv`` row, and namespaced TensorBoard scalars (``losses/...``)."""
        header = []
        if self._progress_fields is None:
            self._progress_fields = list(row)
            header = [self._progress_fields]
        self._append(PROGRESS, [*header, [row.get(k, "") for k in self._progress_fields]])
        self.tb.scalars(scalars, step)
        self.tb.flush()
        for fh in self._files.values():
            fh.flush()

    def _append(self, name: str, rows: list) -> None:
        """CSV ``rows`` onto ``name`` (buffered; ``log_progress`` and checkpoints flush), and
        onto its digest, which the next checkpoint records."""
        buf = io.StringIO()
        csv.writer(buf).writerows(rows)
        data, fh = buf.getvalue().encode(), self._files[name]
        if fileio.FAULT is not None:
            fileio.fault_point(name, lambda: (fh.write(data[:len(data) // 2]), fh.flush()))
        fh.write(data)
        self._sha[name].update(data)

    # -- checkpoints -------------------------------------------------------------------------
    def checkpoint_files(self) -> list[Path]:
        """Where resume looks, newest first: latest, final, latest-1, ..."""
        return [self.latest, self.ckpt_dir / "final.ckpt", *self.older]

    def save_checkpoint(self, state: dict[str, Any], timesteps: int, final: bool = False) -> None:
        """Write ``state`` (pytrees, arrays, numbers, strings) atomically to latest.ckpt, after
        shifting the previous ones down (latest -> latest-1 -> latest-2).

        With it go the logs' sizes and the sha256 of those bytes (``log_damage``); the logs are
        fsynced first, so that a checkpoint never outlives, on disk, the rows it counts.
        """
        for fh in self._files.values():
            fh.flush()
            os.fsync(fh.fileno())
        doc = {"format": CKPT_FORMAT, "version": CKPT_VERSION, "timesteps": int(timesteps),
               "logs": {name: fh.tell() for name, fh in self._files.items()},
               "log_sha256": {name: sha.hexdigest() for name, sha in self._sha.items()},
               "state": state}
        data = dump_checked(doc)
        for newer, older in reversed(list(pairwise([self.latest, *self.older]))):
            if newer.exists():
                os.replace(newer, older)
        atomic_write(self.latest, data)
        if final:
            atomic_write(self.ckpt_dir / "final.ckpt", data)

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The newest intact checkpoint that the logs match (``log_damage``), or None when the
        run has none.

        One that is corrupt, or whose logs were damaged since it was written, is reported on
        stderr and skipped: resuming from an older one cuts the logs back to where they are
        whole and trains those iterations again, to the same bytes. A ScnError if none is left
        (nothing is changed). A run without any checkpoint is trained from its start, which is
        said on stderr when it had logged iterations (their checkpoints were deleted, or it was
        stopped before its first).
        """
        logs = {name: _read_bytes(self.path / name) for name in LOGS}
        corrupt, unmatched = [], []
        for path in (p for p in self.checkpoint_files() if p.exists()):
            try:
                doc = read_checkpoint(path)
            except ScnError as e:
                corrupt.append(str(e))
                continue
            damage = next(filter(None, (log_damage(doc, n, logs[n]) for n in LOGS)), None)
            if damage is not None:
                unmatched.append(f"{path.name} does not match the logs: {damage}")
                continue
            for message in corrupt + unmatched:
                print(f"scn: warning: {message}; resuming {self.path} from {path.name} "
                      f"(timesteps {doc['timesteps']}) instead", file=sys.stderr)
            return doc
        if unmatched:
            raise ScnError(f"cannot resume {self.path}: no intact checkpoint matches its logs "
                           f"({'; '.join(corrupt + unmatched)}); nothing was changed; restore "
                           "the logs, or delete it and train it again")
        if corrupt:
            raise ScnError(f"cannot resume {self.path}: no intact checkpoint "
                           f"({'; '.join(corrupt)}); nothing was changed; delete it or train "
                           "into another directory")
        rows = max((logs[PROGRESS] or b"").count(b"\n") - 1, 0)
        if rows:
            print(f"scn: warning: {self.path} has no checkpoint (they were deleted, or it was "
                  f"stopped before its first): training it from the start, without the {rows} "
                  f"iteration(s) in its {PROGRESS}", file=sys.stderr)
        return None

    def end_checkpoint(self, timesteps: int) -> tuple[Path, dict[str, Any]] | None:
        """``(path, document)`` of an intact checkpoint at ``timesteps`` (final.ckpt first): the
        state a finished run ended in, from which its policy file can be written again."""
        for path in (self.ckpt_dir / "final.ckpt", self.latest, *self.older):
            try:
                doc = read_checkpoint(path) if path.exists() else None
            except ScnError:
                continue
            if doc is not None and int(doc["timesteps"]) == timesteps:
                return path, doc
        return None

    # -- end ---------------------------------------------------------------------------------
    def write_summary(self, summary: dict[str, Any]) -> dict[str, Any]:
        """summary.json from the episode returns, once episodes.csv is checked to hold exactly
        what this run wrote (a resumed run's prefix was checked against its checkpoint)."""
        fh = self._files[EPISODES]
        fh.flush()
        if hashlib.sha256(_read_bytes(self.path / EPISODES) or b"").digest() \
                != self._sha[EPISODES].digest():
            raise ScnError(f"{self.path / EPISODES} changed while the run trained (another "
                           f"writer, or an edit); {SUMMARY} was not written")
        summary = {**summary, **episode_stats(self.episode_returns),
                   "episodes": len(self.episode_returns), "status": "finished"}
        atomic_write(self.path / SUMMARY, json.dumps(summary, indent=2).encode())
        return summary

    def close(self) -> None:
        """Close the logs and release the lock (if this writer took it)."""
        for fh in self._files.values():
            fh.close()
        self._files = {}
        if self.tb is not None:
            self.tb.close()
            self.tb = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None


def _read_bytes(path: Path) -> bytes | None:
    """A log's bytes, or None when it does not exist."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        return None


def _log_size(checkpoint: dict | None, name: str) -> int:
    return 0 if checkpoint is None else int(checkpoint["logs"].get(name, 0))


def log_damage(checkpoint: dict | None, name: str, data: bytes | None) -> str | None:
    """Why the log ``name`` (its bytes; None: missing) is not as ``checkpoint`` left it, or None.

    A checkpoint records each log's size and (version 2) the sha256 of those bytes: the log must
    begin with exactly them. Whatever follows was written after the checkpoint (rows of
    iterations it does not hold, a row torn by a kill) and is cut off on resume. For a
    checkpoint written before the digests, only what the bytes themselves show is checked: the
    log is at least that long, and that prefix is whole rows that parse (``_parse_log``); a
    value edited in place, or rows deleted and as many bytes of rows put back, pass unnoticed.
    """
    size = _log_size(checkpoint, name)
    if size == 0:
        return None
    if data is None:
        return f"{name} is missing (the checkpoint counts {size} bytes of it)"
    if len(data) < size:
        return (f"{name} has {len(data)} bytes, fewer than the {size} the checkpoint counts "
                "(it was cut short)")
    digest = (checkpoint.get("log_sha256") or {}).get(name)
    if digest is not None:
        if hashlib.sha256(data[:size]).hexdigest() != digest:
            return (f"the first {size} bytes of {name} are not the ones the checkpoint counts "
                    "(edited, or rows removed or replaced, since)")
        return None
    try:
        _parse_log(name, data[:size])
    except ValueError as e:
        return f"{e}, within the {size} bytes the checkpoint counts"
    return None


def _parse_log(name: str, data: bytes) -> list[list[str]]:
    """The rows of a log (the header first): whole lines, as many fields in every row as in the
    header, numbers in episodes.csv; a ValueError saying where otherwise."""
    if not data:
        return []
    if not data.endswith(b"\n") or b"\0" in data:
        raise ValueError(f"{name} ends inside a row" if not data.endswith(b"\n")
                         else f"{name} holds NUL bytes")
    try:
        rows = list(csv.reader(io.StringIO(data.decode())))
    except (UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"{name} is not CSV text ({e})") from None
    header = rows[0]
    if name == EPISODES and tuple(header) != EPISODE_FIELDS:
        raise ValueError(f"{name} header {','.join(header)!r} is not {','.join(EPISODE_FIELDS)}")
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(header) or (name == EPISODES and not all(map(_is_number, row))):
            raise ValueError(f"{name} line {n} ({','.join(row)!r}) is not a row of "
                             f"{','.join(header[:3])},...")
    return rows


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _remove_stale_builds(path: Path) -> None:
    """Remove ``.NAME.tmp-PID`` siblings of ``path`` left by processes that are dead."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        pid = tmp.name.rpartition("-")[2]
        if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)):
            shutil.rmtree(tmp, ignore_errors=True)


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        pass
    return True


# -- the run's lock ------------------------------------------------------------------------------
LOCK_SUFFIX = ".lock"
LOCKS_ENV = "SCN_RUN_LOCKS"
"""Environment variable: the tokens (space-separated) of run locks that the process which started
this one holds for it. A sweep sets it for its training subprocesses, whose runs it has locked."""
_HELD: dict[str, RunLock] = {}
"""The run locks this process holds, by real path (a sweep's, which ``InlineExecutor`` trains in
this very process)."""


def lock_path(run_dir: str | os.PathLike) -> Path:
    """``RUN_DIR.lock``: beside the run directory rather than in it, because it must exist before
    the directory does (a run is built under a temporary name and renamed into place)."""
    path = Path(os.path.abspath(run_dir))
    return path.with_name(path.name + LOCK_SUFFIX)


def _holder_text(words: list[str]) -> str:
    """``pid PID on HOST since TIME`` from a lock file's words (``PID HOST TOKEN TIME``; lock
    files written before the time have three words)."""
    if not words:
        return "another process"  # being taken: the holder writes its line after the flock
    text = f"pid {words[0]}" + (f" on {words[1]}" if len(words) > 1 else "")
    return text + (f" since {words[3]}" if len(words) > 3 else "")


class RunLock:
    """An exclusive, non-blocking ``flock`` on ``RUN_DIR.lock`` (which records the holder's pid,
    host, a random ``token`` and when it was taken): one writer per run directory, be it a sweep
    or ``scn train`` (``RunDir`` takes it).

    An ``flock`` rather than a lock file's mere existence, because the kernel drops it with the
    last process holding it: a killed writer never leaves a stale lock behind, and a lock file
    found on disk with no holder is simply taken over. ``acquire`` returns None when a live
    process holds it. The token tells a sweep's training subprocess that its run's lock is held
    for it (``LOCKS_ENV``), and a Ray node whether it sees the driver's files: only a node that
    reads this very file finds it there (``scn.experiments.sweep.ray_executor``).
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
                token, since = secrets.token_hex(8), time.strftime("%Y-%m-%dT%H:%M:%S%z")
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()} {socket.gethostname()} {token} {since}\n".encode())
                lock = cls(path, fd, token)
                _HELD[os.path.realpath(path)] = lock
                return lock
            os.close(fd)
        raise ScnError(f"could not take the lock {path}")

    @staticmethod
    def holder(path: Path) -> str:
        """Who holds it (``pid PID on HOST since TIME``, as the holder wrote it), for messages."""
        try:
            return _holder_text(path.read_text().split())
        except OSError:
            return "another process"

    @staticmethod
    def live_holder(path: Path) -> str | None:
        """Who holds it (as ``holder``) if a live process may, else None; read-only, so that a
        preview never competes with a sweep for the lock. A holder on another host counts as
        live (its pid cannot be checked from here)."""
        try:
            words = path.read_text().split()
        except FileNotFoundError:
            return None
        except OSError:
            return "another process"
        if words and len(words) > 1 and words[1] == socket.gethostname() \
                and words[0].isdigit() and not pid_alive(int(words[0])):
            return None
        return _holder_text(words)

    @staticmethod
    def held_for_this_process(path: Path) -> bool:
        """Whether this process may write the run without taking its lock: it holds the lock
        itself (a sweep training inline), or the process that started it does (a sweep's
        training subprocess: the token in the lock file is one of ``LOCKS_ENV``'s)."""
        if os.path.realpath(path) in _HELD:
            return True
        tokens = os.environ.get(LOCKS_ENV, "").split()
        if not tokens:
            return False
        try:
            words = path.read_text().split()
        except (OSError, UnicodeDecodeError):
            return False
        return len(words) > 2 and words[2] in tokens

    @property
    def held(self) -> bool:
        return self.fd >= 0

    @classmethod
    def remove_stale(cls, root: Path) -> int:
        """Delete every ``*.lock`` under ``root`` that no live process holds; returns how many.

        A killed writer's lock files are harmless (the next writer takes them over) but would
        stay on disk for runs no later sweep touches."""
        removed = 0
        for path in root.rglob("*" + LOCK_SUFFIX):
            lock = cls.acquire(path)
            if lock is not None:
                lock.release()  # unlinks it
                removed += 1
        return removed

    def release(self) -> None:
        if self.fd < 0:
            return
        if _HELD.get(os.path.realpath(self.path)) is self:
            del _HELD[os.path.realpath(self.path)]
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self.fd)
        self.fd = -1


# -- paths and readers --------------------------------------------------------------------------
def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """A checkpoint file's document; a ScnError naming it if it is corrupt or truncated."""
    try:
        doc, _ = load_checked(Path(path).read_bytes(), CKPT_KEYS)
        if doc.get("format") != CKPT_FORMAT:
            raise ValueError("not an scn checkpoint")
        doc["timesteps"], doc["logs"], doc["state"]
    except Exception as e:
        raise ScnError(f"checkpoint {path} is corrupt or truncated ({type(e).__name__}: "
                       f"{e})") from e
    return doc


def env_dirname(env_id: str) -> str:
    """The directory name of an env id (``ALE/Pong-v5`` -> ``ALE_Pong-v5``)."""
    return env_id.replace("/", "_")


def run_path(env_id: str, algo: str, policy: str, seed: int) -> str:
    """A run's directory relative to its runs directory: ``<env>/<algo>/<policy>/seed-<n>``."""
    return f"{env_dirname(env_id)}/{algo}/{policy}/seed-{seed}"


def is_run_dir(path: str | os.PathLike) -> bool:
    return (Path(path) / CONFIG).is_file()


def _json_object(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict):
        raise ValueError("not a JSON object")
    return doc


def read_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """``config.json`` of a run directory; a ScnError if it is missing or corrupt."""
    path = Path(run_dir) / CONFIG
    if not path.is_file():
        raise ScnError(f"{run_dir} is not a run directory (no {CONFIG})")
    try:
        return _json_object(path)
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ScnError(f"{path} is corrupt ({type(e).__name__}: {e})") from e


def read_summary(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """``summary.json`` (None while the run has not finished); a ScnError if it is corrupt."""
    path = Path(run_dir) / SUMMARY
    if not path.is_file():
        return None
    try:
        return _json_object(path)
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ScnError(f"{path} is corrupt ({type(e).__name__}: {e})") from e


ARCHIVED = ".gz"
"""Suffix of the compressed logs of an archived run (``episodes.csv.gz``, ``progress.csv.gz``,
written by ``scn archive``); every reader here takes either form."""


def log_file(run_dir: str | os.PathLike, name: str) -> Path | None:
    """The path of the log ``name`` of a run directory, plain or archived (``name.gz``)."""
    for path in (Path(run_dir) / name, Path(run_dir) / (name + ARCHIVED)):
        if path.is_file():
            return path
    return None


def _read_text(path: Path) -> str:
    if path.name.endswith(ARCHIVED):
        with gzip.open(path, "rt", newline="") as f:
            return f.read()
    with open(path, newline="") as f:
        return f.read()


def read_episodes(run_dir: str | os.PathLike, tolerate_torn_tail: bool = False
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``episodes.csv`` as ``(steps [E], returns [E])``; empty arrays when there is none.

    ``tolerate_torn_tail``: drop a malformed last line (a run killed while appending) instead of
    raising. Raises ValueError for any other malformed content.
    """
    path = log_file(run_dir, EPISODES)
    if path is None:
        return np.zeros(0), np.zeros(0)
    reader = csv.reader(io.StringIO(_read_text(path)))
    header = next(reader, None)
    if header is None or "timesteps" not in header or "return" not in header:
        raise ValueError(f"{EPISODES} header {header!r} lacks timesteps,return")
    it, ir = header.index("timesteps"), header.index("return")
    rows = list(reader)
    steps, rets = [], []
    for n, row in enumerate(rows, start=2):
        if not row:
            continue
        try:
            if len(row) != len(header):
                raise ValueError
            s, r = float(row[it]), float(row[ir])
        except ValueError:
            if tolerate_torn_tail and n == len(rows) + 1:
                break
            raise ValueError(f"{EPISODES} line {n}: {','.join(row)!r} is not "
                             "timesteps,return,...") from None
        steps.append(s)
        rets.append(r)
    return np.asarray(steps, float), np.asarray(rets, float)


def read_log_rows(run_dir: str | os.PathLike, name: str) -> list[dict[str, str]]:
    """The CSV log ``name``'s rows as string dicts, plain or archived (empty when there is none)."""
    path = log_file(run_dir, name)
    if path is None:
        return []
    return list(csv.DictReader(io.StringIO(_read_text(path))))


def read_progress(run_dir: str | os.PathLike) -> list[dict[str, str]]:
    """``progress.csv`` rows as string dicts (empty when there is none)."""
    return read_log_rows(run_dir, PROGRESS)


def last_progress_timesteps(run_dir: str | os.PathLike) -> int | None:
    """The env steps of the last readable ``progress.csv`` row, or None."""
    try:
        rows = read_progress(run_dir)
    except (OSError, csv.Error, UnicodeDecodeError):
        return None
    for row in reversed(rows):
        try:
            return int(float(row["timesteps"]))
        except (KeyError, TypeError, ValueError):
            continue
    return None
