"""Where a sweep's runs train: one small interface (``slots``, ``running``, ``submit``, ``wait``,
``close``) and three executors.

* ``LocalExecutor``: ``python -m scn.cli train ...`` subprocesses on this machine, so that a crash
  takes down that run only; the child inherits the run's lock and dies with the sweep.
* ``RayExecutor``: one Ray task per run, each starting the same subprocess on a Ray node (the runs
  directory must be on a file system every node sees).
* ``InlineExecutor``: one run at a time in the driver process, so that trainers registered only in
  this process (a test's) and debuggers work with sweeps.

The scheduler (``scheduler.py``) sees only the interface, so it can be tested with an in-memory
executor.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scn import raylink
from scn.errors import ScnError
from scn.experiments.sweep.grid import Cell
from scn.experiments.sweep.locks import RunLock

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
    """How a job ended: the training process's exit status and, if it failed, why (one line)."""

    returncode: int
    error: str = ""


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


def run_train_command(args: list[str], log_path: str, die_with_parent: bool = False
                      ) -> tuple[int, str]:
    """Run ``python -m scn.cli ARGS`` with output appended to ``log_path``; (status, error line)."""
    with open(log_path, "ab") as log:
        _log_header(log, args)
        rc = subprocess.call(train_command(args, die_with_parent), stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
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
                                pass_fds=tuple(j.lock.fd for j in job.jobs))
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


class RayExecutor(Executor):
    """One Ray task per run, each running the training subprocess on a Ray node.

    ``address=None`` starts a local Ray instance with ``workers`` CPUs (default: this machine's);
    ``"auto"`` or ``"HOST:PORT"`` joins a running cluster (``scn.raylink``). ``workers`` defaults
    to the cluster's CPU count. A Ray this executor started or joined is shut down by ``close``.
    """

    def __init__(self, workers: int | None = None, address: str | None = None,
                 connect_timeout: float = 10.0):
        _check_workers(workers)
        self._owns = raylink.connect(address, workers or os.cpu_count() or 1, "--executor ray",
                                     connect_timeout)
        import ray

        self._ray = ray
        self.slots = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        # no retries: the driver decided the resume flag; a lost task is a failed run, resumed
        # by the next sweep
        self._task = ray.remote(num_cpus=1, max_retries=0)(run_train_command)
        self._refs: dict[Any, Job] = {}

    @property
    def running(self) -> int:
        return len(self._refs)

    def submit(self, job: Job) -> None:
        args = job.cell.train_args(job.path, job.resume)
        self._refs[self._task.remote(args, str(job.log), True)] = job

    def wait(self) -> tuple[Job, Outcome]:
        ready, _ = self._ray.wait(list(self._refs), num_returns=1)
        job = self._refs.pop(ready[0])
        try:
            rc, err = self._ray.get(ready[0])
        except self._ray.exceptions.RayError as e:
            return job, Outcome(-1, f"Ray task failed: {raylink.first_line(e)}")
        return job, Outcome(rc, err)

    def close(self) -> None:
        for ref in self._refs:
            with contextlib.suppress(Exception):
                self._ray.cancel(ref, force=True)
        self._refs = {}
        if self._owns:
            raylink.shutdown()
            self._owns = False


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


def make_executor(kind: str, workers: int | None = None, ray_address: str | None = None
                  ) -> Executor:
    """``local``, ``ray`` (``ray_address``: None starts a local Ray, ``auto`` joins one) or
    ``inline`` (in this process, one at a time: ``workers`` may only be 1)."""
    if kind not in EXECUTORS:
        raise ScnError(f"unknown executor {kind!r}: accepted: {', '.join(EXECUTORS)}")
    if kind != "ray" and ray_address is not None:
        raise ScnError("a Ray address needs the ray executor")
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(workers, ray_address)
    _check_workers(workers)
    if workers not in (None, 1):
        raise ScnError(f"the inline executor trains one run at a time: workers 1, not {workers}")
    return InlineExecutor()
