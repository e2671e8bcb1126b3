"""Where a sweep's runs train: one small interface (``slots``, ``running``, ``submit``, ``wait``,
``close``) and three executors.

* ``LocalExecutor``: ``python -m scn.cli train ...`` subprocesses on this machine, so that a crash
  takes down that run only; the child inherits the run's lock (told so by ``LOCKS_ENV``, the
  run directory takes no second one) and dies with the sweep.
* ``RayExecutor`` (``ray_executor.py``): one Ray task per run, each starting the same subprocess
  on a Ray node, which trains into the driver's runs directory where the node sees it and into
  its own scratch directory otherwise, shipping the run back through Ray.
* ``InlineExecutor``: one run at a time in the driver process, so that trainers registered only in
  this process (a test's) and debuggers work with sweeps.

The scheduler (``scheduler.py``) sees only the interface, so it can be tested with an in-memory
executor.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scn.errors import ScnError
from scn.experiments.sweep.grid import Cell
from scn.rundir import LOCKS_ENV, RunLock

EXECUTORS: tuple[str, ...] = ("local", "ray", "inline")


@dataclass
class Job:
    """A cell being trained: where, with which resume flag, logging where, under which lock."""

    index: int
    cell: Cell
    path: Path
    resume: bool
    log: Path
    lock: RunLock
    started: float = field(default_factory=time.time)
    members: tuple[Job, ...] = ()
    """Other seeds of the same cell trained in this job's process (``scn train --seeds``, one
    XLA program for JAX-native envs), same resume flag; each keeps its own path, lock and log
    (the group's output goes to this job's log)."""

    @property
    def jobs(self) -> tuple[Job, ...]:
        """This job and its members, in seed order of submission."""
        return (self, *self.members)

    def train_args(self) -> list[str]:
        """The ``scn train`` arguments of the job (of the whole group, if it has members)."""
        if not self.members:
            return self.cell.train_args(self.path, self.resume)
        template = self.path.with_name("seed-{seed}")
        return self.cell.seeds_train_args([j.cell.seed for j in self.jobs], str(template),
                                          self.resume)


@dataclass(frozen=True)
class Outcome:
    """How a job ended: the training process's exit status, if it failed why (one line), and a
    note for the sweep's line about the run (``"1 lost node(s) survived"``)."""

    returncode: int
    error: str = ""
    note: str = ""


def error_line(log: Path, returncode: int) -> str:
    """The line that says why a training process failed: its ``scn: error:`` line if any."""
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        lines = []
    tail = lines[-40:]
    for ln in reversed(tail):
        if ln.startswith("scn: error:"):
            return ln
    if returncode < 0:
        return f"killed by signal {-returncode}"
    return (tail[-1] if tail else "no output") + f" (exit status {returncode})"


# Linux: start ``scn.cli`` in a process that dies with the one that started it (a killed sweep,
# or a Ray worker killed by a cancelled task or an ended job, takes its training process along).
# Set in the child, then exec'd, rather than with ``preexec_fn``, which is unsafe in threaded
# workers.
_DIE_WITH_PARENT = (
    "import ctypes, os, sys\n"
    "ctypes.CDLL(None).prctl(1, 9)  # PR_SET_PDEATHSIG = SIGKILL\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit('scn: error: the process that started this run has exited')\n"
    "os.execv(sys.executable, [sys.executable, '-m', 'scn.cli', *sys.argv[2:]])\n"
)


def train_command(args: list[str], die_with_parent: bool = False) -> list[str]:
    """The command line of ``scn ARGS`` in this interpreter."""
    if die_with_parent and sys.platform == "linux":
        return [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *args]
    return [sys.executable, "-m", "scn.cli", *args]


def _log_header(log, args: list[str], how: str = "") -> None:
    """One line per attempt, so that a log appended to by several sweeps says which is which."""
    log.write(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()}: {how}scn "
              f"{' '.join(args)}\n".encode())
    log.flush()


def _point_members_to(job: Job) -> None:
    """A line in each member's log naming the log the group writes to."""
    for member in job.members:
        with open(member.log, "ab") as log:
            _log_header(log, job.train_args(), f"trained with {job.path.name} (output in "
                        f"{job.log.name}): ")


def locks_env(tokens: list[str]) -> dict[str, str]:
    """The environment of a training process whose runs' locks (their ``tokens``) the caller
    holds for it: ``scn train`` there writes those runs without taking their locks again."""
    return {**os.environ, LOCKS_ENV: " ".join(tokens)}


def run_train_command(args: list[str], log_path: str, die_with_parent: bool = False,
                      lock_tokens: list[str] | None = None) -> tuple[int, str]:
    """Run ``python -m scn.cli ARGS`` with output appended to ``log_path``; (status, error line).
    ``lock_tokens``: of the run locks held for it (``locks_env``)."""
    with open(log_path, "ab") as log:
        _log_header(log, args)
        rc = subprocess.call(train_command(args, die_with_parent), stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             env=locks_env(lock_tokens) if lock_tokens else None)
    return rc, "" if rc == 0 else error_line(Path(log_path), rc)


class Executor(ABC):
    """Where the training processes of a sweep run. ``slots``: how many at once."""

    slots: int = 1
    groups_seeds: bool = False
    """Whether it trains a ``Job`` with ``members`` (several seeds in one process); the
    scheduler forms such groups only for executors that do."""

    @property
    @abstractmethod
    def running(self) -> int:
        """Jobs submitted and not yet returned by ``wait``."""

    @abstractmethod
    def submit(self, job: Job) -> None:
        """Start a job (the caller keeps ``running < slots``)."""

    @abstractmethod
    def wait(self) -> tuple[Job, Outcome]:
        """Block until one submitted job ends."""

    def close(self) -> None:  # noqa: B027 (optional hook: nothing to stop by default)
        """Stop whatever still runs (their runs resume from their last checkpoint later)."""


def _check_workers(workers: int | None) -> None:
    if workers is not None and workers < 1:
        raise ScnError(f"workers must be at least 1, got {workers}")


class LocalExecutor(Executor):
    """``workers`` training subprocesses at a time on this machine (default: one per CPU).

    Each training process dies with the sweep (Linux: a parent-death signal), so killing the
    sweep alone leaves no run training unsupervised; the next sweep resumes it.
    """

    groups_seeds = True

    def __init__(self, workers: int | None = None):
        _check_workers(workers)
        self.slots = workers if workers is not None else os.cpu_count() or 1
        self._procs: dict[subprocess.Popen, tuple[Job, Any]] = {}

    @property
    def running(self) -> int:
        return len(self._procs)

    def submit(self, job: Job) -> None:
        args = job.train_args()
        log = open(job.log, "ab")  # noqa: SIM115 (closed in wait/close)
        _log_header(log, args)
        _point_members_to(job)
        # the child inherits the runs' locks, which stay held while it trains
        proc = subprocess.Popen(train_command(args, die_with_parent=True), stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                pass_fds=tuple(j.lock.fd for j in job.jobs),
                                env=locks_env([j.lock.token for j in job.jobs]))
        self._procs[proc] = (job, log)

    def wait(self) -> tuple[Job, Outcome]:
        if not self._procs:
            raise RuntimeError("no running job")
        while True:
            for proc, (job, log) in list(self._procs.items()):
                rc = proc.poll()
                if rc is not None:
                    del self._procs[proc]
                    log.close()
                    return job, Outcome(rc, "" if rc == 0 else error_line(job.log, rc))
            time.sleep(0.05)

    def close(self) -> None:
        for proc in self._procs:
            with contextlib.suppress(ProcessLookupError):
                proc.terminate()
        deadline = time.time() + 10
        for proc, (_, log) in self._procs.items():
            try:
                proc.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            log.close()
        self._procs = {}


class InlineExecutor(Executor):
    """One run at a time, trained in this process by ``scn.trainers.train``.

    The subprocess executors start a fresh interpreter, which knows only the built-in trainers
    and runs outside a debugger; this one sees whatever this process registered and stops at its
    breakpoints. A ``ScnError`` fails the run with ``scn: error: MESSAGE`` (written to the run's
    log, as ``scn train`` would print it); any other exception propagates, traceback and all,
    ending the sweep (its runs resume on the next one).
    """

    slots = 1
    groups_seeds = True

    def __init__(self) -> None:
        self._queue: deque[Job] = deque()

    @property
    def running(self) -> int:
        return len(self._queue)

    def submit(self, job: Job) -> None:
        self._queue.append(job)

    def wait(self) -> tuple[Job, Outcome]:
        if not self._queue:
            raise RuntimeError("no running job")
        from scn.trainers import train_seeds

        job = self._queue.popleft()
        _point_members_to(job)
        with open(job.log, "ab") as log:
            _log_header(log, job.train_args(), "inline ")
            try:
                train_seeds([j.cell.run_spec() for j in job.jobs], job.cell.config,
                            [j.path for j in job.jobs], job.resume)
            except ScnError as e:
                line = "scn: error: " + str(e).replace("\n", " ")  # as ``scn train`` prints it
                log.write(f"{line}\n".encode())
                return job, Outcome(2, line)
        return job, Outcome(0)

    def close(self) -> None:
        self._queue.clear()


def _runtime_env(text: str | None) -> dict[str, Any] | None:
    """``--ray-runtime-env``'s JSON object, or None."""
    if text is None:
        return None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ScnError(f"--ray-runtime-env is not JSON ({e})") from e
    if not isinstance(doc, dict):
        raise ScnError("--ray-runtime-env must be a JSON object, e.g. "
                       "'{\"pip\": [\"scn[mujoco]\"]}'")
    return doc


def make_executor(kind: str, workers: int | None = None, ray_address: str | None = None,
                  ray_files: str | None = None, ray_runtime_env: str | None = None) -> Executor:
    """``local``, ``ray`` (``ray_address``: None starts a local Ray, ``auto`` joins one;
    ``ray_files``: ``auto`` (default), ``ship`` or ``shared``, see ``ray_executor``;
    ``ray_runtime_env``: a Ray runtime_env as JSON text) or ``inline`` (in this process, one at
    a time: ``workers`` may only be 1)."""
    if kind not in EXECUTORS:
        raise ScnError(f"unknown executor {kind!r}: accepted: {', '.join(EXECUTORS)}")
    if kind != "ray" and ray_address is not None:
        raise ScnError("a Ray address needs the ray executor")
    for name, value in (("--ray-files", ray_files), ("--ray-runtime-env", ray_runtime_env)):
        if kind != "ray" and value is not None:
            raise ScnError(f"{name} needs the ray executor")
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        from scn.experiments.sweep.ray_executor import FILES, RayExecutor

        if ray_files is not None and ray_files not in FILES:  # before Ray starts
            raise ScnError(f"unknown --ray-files {ray_files!r}: accepted: {', '.join(FILES)}")
        return RayExecutor(workers, ray_address, files=ray_files or "auto",
                           runtime_env=_runtime_env(ray_runtime_env))
    _check_workers(workers)
    if workers not in (None, 1):
        raise ScnError(f"the inline executor trains one run at a time: workers 1, not {workers}")
    return InlineExecutor()
