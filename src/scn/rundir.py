"""The run directory: the unit of record of every training run, its writer and its reader.

```
DIR/
  config.json      everything needed to rerun it, plus package version and git commit
  progress.csv     one row per iteration
  episodes.csv     every finished training episode: timesteps, return, length
  checkpoints/     latest.ckpt (every N iterations), latest-1.ckpt and latest-2.ckpt (the two
                   before it) and final.ckpt (the last one, once the run is done)
  policy.scn       the trained policy (scn.policies.load_policy), written at the end
  summary.json     written last: average episodic reward, final reward (last 100), wall, SPS
  events.*         TensorBoard (EventLog)
```

A directory that exists is never overwritten: ``resume=True`` continues it from its last checkpoint
(CSV rows and TensorBoard events written after that checkpoint are dropped, so a resumed run's logs
equal an uninterrupted run's), anything else is refused.

A kill at any instant leaves nothing or a resumable directory. The directory is built under a
temporary sibling (``.NAME.tmp-PID``, removed by the next start once PID is dead) and renamed into
place with its config.json and checkpoints/. Every file is written atomically
(``scn.fileio.atomic_write``); a checkpoint is a checksummed msgpack document
(``scn.fileio.dump_checked``: ``{"format", "version", "timesteps", "logs", "state", "sha256"}``,
``logs`` being the CSV sizes to cut back to). Before each one is written, latest.ckpt becomes
latest-1.ckpt and latest-1.ckpt latest-2.ckpt (renames), so the newest of the files present is
always the most recent. Resume takes the first intact one of latest, final, latest-1, latest-2:
a corrupt one is reported on stderr and skipped; with none intact it refuses and changes nothing.
Checkpoints without a checksum (written before checksums) are accepted unverified.

Every module that reads runs does it through the readers at the end of this module
(``read_config``, ``read_summary``, ``read_episodes``, ...), and every run path comes from
``run_path``: the file names and the layout have this one owner.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
import os
import shutil
import subprocess
import sys
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

import scn
from scn import fileio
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
KEEP = 3
"""Checkpoints kept: latest.ckpt and the KEEP - 1 before it (latest-1.ckpt, ...)."""
EPISODE_FIELDS = ("timesteps", "return", "length")
# config keys that may differ between the original run and its resumption
_VOLATILE = ("scn_version", "git_commit")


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
        self.config = {**config, "scn_version": scn.__version__, "git_commit": git_commit()}
        self.ckpt_dir = self.path / CHECKPOINTS
        self.latest = self.ckpt_dir / "latest.ckpt"
        self.older = [self.ckpt_dir / f"latest-{i}.ckpt" for i in range(1, KEEP)]
        if resume:
            self._check_resumable()
        else:
            self._create()
        self.episode_returns: list[float] = []
        self._files: dict[str, io.TextIOWrapper] = {}
        self._progress_fields: list[str] | None = None
        self.tb = None

    # -- creation and resumption -------------------------------------------------------------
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

    @property
    def finished(self) -> bool:
        return (self.path / SUMMARY).is_file()

    # -- logs --------------------------------------------------------------------------------
    def open_logs(self, checkpoint: dict | None) -> None:
        """Open CSVs and TensorBoard; on resume, cut them back to the checkpoint's state."""
        offsets = {} if checkpoint is None else checkpoint["logs"]
        for tmp in [*self.path.glob(".*.tmp"), *self.ckpt_dir.glob(".*.tmp")]:
            tmp.unlink()  # atomic_write's, left by a process killed while writing
        for name in (PROGRESS, EPISODES):
            path = self.path / name
            if path.exists():
                with open(path, "r+b") as f:
                    f.truncate(int(offsets.get(name, 0)))
            self._files[name] = open(path, "a", newline="")  # noqa: SIM115 (closed in close())
        if self._files[EPISODES].tell() == 0:
            self._append(EPISODES, [EPISODE_FIELDS])
        else:
            with open(self.path / EPISODES, newline="") as f:
                self.episode_returns = [float(r["return"]) for r in csv.DictReader(f)]
        if self._files[PROGRESS].tell() > 0:
            with open(self.path / PROGRESS, newline="") as f:
                self._progress_fields = next(csv.reader(f))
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
        """CSV ``rows`` onto ``name`` (buffered; ``log_progress`` and checkpoints flush)."""
        buf = io.StringIO()
        csv.writer(buf).writerows(rows)
        text, fh = buf.getvalue(), self._files[name]
        if fileio.FAULT is not None:
            fileio.fault_point(name, lambda: (fh.write(text[:len(text) // 2]), fh.flush()))
        fh.write(text)

    # -- checkpoints -------------------------------------------------------------------------
    def checkpoint_files(self) -> list[Path]:
        """Where resume looks, newest first: latest, final, latest-1, ..."""
        return [self.latest, self.ckpt_dir / "final.ckpt", *self.older]

    def save_checkpoint(self, state: dict[str, Any], timesteps: int, final: bool = False) -> None:
        """Write ``state`` (pytrees, arrays, numbers, strings) atomically to latest.ckpt, after
        shifting the previous ones down (latest -> latest-1 -> latest-2)."""
        for fh in self._files.values():
            fh.flush()
        doc = {"format": CKPT_FORMAT, "version": 1, "timesteps": int(timesteps),
               "logs": {name: fh.tell() for name, fh in self._files.items()}, "state": state}
        data = dump_checked(doc)
        for newer, older in reversed(list(pairwise([self.latest, *self.older]))):
            if newer.exists():
                os.replace(newer, older)
        atomic_write(self.latest, data)
        if final:
            atomic_write(self.ckpt_dir / "final.ckpt", data)

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The newest intact checkpoint, or None when the run has none yet.

        A corrupt one is reported on stderr and skipped; a ScnError if none is intact.
        """
        bad = []
        for path in (p for p in self.checkpoint_files() if p.exists()):
            try:
                doc = read_checkpoint(path)
            except ScnError as e:
                bad.append(str(e))
                continue
            for message in bad:
                print(f"scn: warning: {message}; resuming {self.path} from {path.name} "
                      f"(timesteps {doc['timesteps']}) instead", file=sys.stderr)
            return doc
        if bad:
            raise ScnError(f"cannot resume {self.path}: no intact checkpoint ({'; '.join(bad)}); "
                           "nothing was changed; delete it or train into another directory")
        return None

    # -- end ---------------------------------------------------------------------------------
    def write_summary(self, summary: dict[str, Any]) -> dict[str, Any]:
        summary = {**summary, **episode_stats(self.episode_returns),
                   "episodes": len(self.episode_returns), "status": "finished"}
        atomic_write(self.path / SUMMARY, json.dumps(summary, indent=2).encode())
        return summary

    def close(self) -> None:
        for fh in self._files.values():
            fh.close()
        self._files = {}
        if self.tb is not None:
            self.tb.close()
            self.tb = None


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
