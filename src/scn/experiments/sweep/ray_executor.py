"""``RayExecutor``: one Ray task per run, on a local Ray or a multi-node cluster, with or without
a file system shared with the driver.

Each run is a Ray generator task (``train_on_node``) that starts the same ``scn train``
subprocess the local executor starts, wherever Ray places it. Where the run's files live depends
on whether that node sees the driver's runs directory (``files``):

* ``shared``: the node trains straight into the driver's run directory and appends to its log,
  as on one machine or an NFS-backed cluster; nothing is copied.
* ``ship``: the node trains into a scratch directory on its own disk (``$SCN_RAY_SCRATCH``, else
  the system's temporary directory) and ships the run back through Ray's object store
  (``travel.py``): the changed files at every new checkpoint, and once more when training ends.
  The driver installs them into the runs directory and appends the output to the run's log; the
  scratch directory is deleted when the task ends. A resumed run's directory is shipped to the
  node that gets it (only when that node needs it: the archive travels as an object reference).
* ``auto`` (default): each task checks whether it sees the run's lock file with the random token
  the driver just wrote into it; if so it is ``shared``, else ``ship``.

A node that dies (or a Ray worker that crashes) takes its run's training process with it; the run
is resumed from the last checkpoint the driver holds on another node, up to ``node_retries``
times per run, so the sweep ends with the run finished and its files what an uninterrupted run
writes. A run that fails by itself (its training process exits non-zero: bad settings, a missing
extra on that node) is reported with its ``scn: error:`` line, as with the local executor.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scn import raylink
from scn.errors import ScnError
from scn.experiments.sweep import travel
from scn.experiments.sweep.executors import (
    Executor,
    Job,
    Outcome,
    _check_workers,
    _log_header,
    error_line,
    run_train_command,
    train_command,
)
from scn.rundir import is_run_dir

FILES: tuple[str, ...] = ("auto", "ship", "shared")
SCRATCH_ENV = "SCN_RAY_SCRATCH"
"""Environment variable of a Ray node: where its runs train when they are shipped."""


def with_out(args: list[str], out: str) -> list[str]:
    """``scn train`` arguments with their ``--out`` value replaced."""
    args = list(args)
    args[args.index("--out") + 1] = out
    return args


def sees_driver_files(lock_path: str, token: str) -> bool:
    """Whether this node reads the driver's lock file of the run, with the token just written."""
    try:
        return token in Path(lock_path).read_text()
    except (OSError, UnicodeDecodeError):
        return False


def _node() -> str:
    """This node, for messages: ``HOST (ray node ID8)``."""
    ray = sys.modules.get("ray")  # imported in a Ray worker; a test may call the task directly
    node_id = ray.get_runtime_context().get_node_id()[:8] if ray and ray.is_initialized() else "?"
    return f"{socket.gethostname()} (ray node {node_id})"


def train_on_node(args: list[str], files: str, lock_path: str, token: str, log_path: str,
                  resume_from: list[Any], poll_s: float = 0.5) -> Iterator[travel.Shipment]:
    """The Ray task of one run: train it on this node, yielding ``Shipment`` s.

    Args:
        args: ``scn train`` arguments with the driver's run directory as ``--out``.
        files: ``auto``, ``ship`` or ``shared`` (module docstring).
        lock_path, token: the driver's lock file of the run and the token in it (``auto``,
            ``shared``: does this node see the driver's files?).
        log_path: the driver's log of the run (written here only when shared).
        resume_from: ``[]`` for a new run, else ``[ObjectRef of travel.pack bytes]`` (in a
            list, so that Ray fetches it only if this node ships).
        poll_s: how often the run directory is checked for a new checkpoint.

    Yields a ``Shipment`` per new checkpoint (ship only) and a final one once training ends.
    """
    where = _node()
    shared = files == "shared" or (files == "auto" and sees_driver_files(lock_path, token))
    if files == "shared" and not sees_driver_files(lock_path, token):
        yield travel.Shipment(b"", b"", True, 2, f"scn: error: --ray-files shared, but {where} "
                              f"does not see the driver's runs directory ({lock_path} is not "
                              "there or not the driver's): use --ray-files auto or ship", where)
        return
    if shared:
        rc, err = run_train_command(args, log_path, die_with_parent=True, lock_tokens=[token])
        yield travel.Shipment(b"", b"", True, rc, err, where)
        return
    yield from _train_in_scratch(args, resume_from, where, poll_s)


def _train_in_scratch(args: list[str], resume_from: list[Any], where: str, poll_s: float
                      ) -> Iterator[travel.Shipment]:
    root = os.environ.get(SCRATCH_ENV) or None
    if root:
        Path(root).mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix="scn-run-", dir=root))
    proc = None
    try:
        run = scratch / Path(args[args.index("--out") + 1]).name
        shipped: dict[str, travel.FileStat] = {}
        if resume_from:
            import ray

            travel.unpack(ray.get(resume_from[0]), run)
            shipped = travel.mark_shipped(run)  # the driver has these already
        log_path = scratch / "output.log"
        cmd_args = with_out(args, str(run))
        with open(log_path, "ab") as log:
            _log_header(log, cmd_args, f"{where}, files shipped to the driver: ")
            proc = subprocess.Popen(train_command(cmd_args, die_with_parent=True), stdout=log,
                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        sent = 0

        def shipment(final: bool = False, rc: int = 0, err: str = "") -> travel.Shipment:
            nonlocal sent
            start = time.perf_counter()
            archive = travel.snapshot(run, shipped)
            with open(log_path, "rb") as f:
                f.seek(sent)
                out = f.read()
            sent += len(out)
            return travel.Shipment(archive, out, final, rc, err, where,
                                   time.perf_counter() - start)

        latest = run / "checkpoints" / "latest.ckpt"
        seen = _stat(latest)
        while proc.poll() is None:
            time.sleep(poll_s)
            now = _stat(latest)
            if now != seen:
                seen = now
                yield shipment()
        rc = proc.returncode
        final = shipment(True, rc, "" if rc == 0 else error_line(log_path, rc))
    finally:
        if proc is not None and proc.poll() is None:  # the task was cancelled
            proc.kill()
            proc.wait()
        shutil.rmtree(scratch, ignore_errors=True)
    yield final  # after the clean-up: once the driver has the run, the node holds nothing


def _stat(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return st.st_mtime_ns, st.st_ino


@dataclass
class Traffic:
    """What a run's shipments cost: how many, their bytes (archives and output), the seconds the
    nodes spent packing them and the driver installing them."""

    shipments: int = 0
    bytes: int = 0
    pack_s: float = 0.0
    install_s: float = 0.0

    def line(self) -> str:
        return (f"{self.shipments} shipments, {self.bytes / 1e6:.2f} MB, packed in "
                f"{self.pack_s:.2f} s, installed in {self.install_s:.2f} s")


@dataclass
class _Flight:
    """A job's Ray task, how many times its node was lost so far, what it shipped."""

    job: Job
    lost: int = 0
    traffic: Traffic = field(default_factory=Traffic)


class RayExecutor(Executor):
    """One Ray task per run (module docstring).

    ``address=None`` starts a local Ray instance with ``workers`` CPUs (default: this machine's);
    ``"auto"`` or ``"HOST:PORT"`` joins a running cluster (``scn.raylink``). ``workers`` defaults
    to the cluster's CPU count. ``files``: ``auto``, ``ship`` or ``shared``. ``resources``: Ray
    custom resources each task needs (to keep runs on some nodes). ``node_retries``: how many
    lost nodes a run survives. ``runtime_env``: Ray's runtime_env for every task (how nodes get
    ``scn``'s extras: ``{"pip": ["scn[mujoco]"]}``). A Ray this executor started or joined is
    shut down by ``close``.
    """

    def __init__(self, workers: int | None = None, address: str | None = None,
                 connect_timeout: float = 10.0, files: str = "auto",
                 resources: Mapping[str, float] | None = None, node_retries: int = 3,
                 poll_s: float = 0.5, runtime_env: dict[str, Any] | None = None):
        _check_workers(workers)
        if files not in FILES:
            raise ScnError(f"unknown --ray-files {files!r}: accepted: {', '.join(FILES)}")
        if node_retries < 0:
            raise ScnError(f"node_retries must be non-negative, got {node_retries}")
        self._owns = raylink.connect(address, workers or os.cpu_count() or 1, "--executor ray",
                                     connect_timeout, runtime_env)
        import ray

        self._ray = ray
        self.files, self.node_retries, self.poll_s = files, node_retries, poll_s
        self.slots = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        # no Ray retries: a lost task is resumed here, from the checkpoint the driver holds
        options: dict[str, Any] = {"num_cpus": 1, "max_retries": 0}
        if resources:
            options["resources"] = dict(resources)
        self._task = ray.remote(**options)(train_on_node)
        self._flights: dict[Any, _Flight] = {}
        self.traffic: dict[str, Traffic] = {}
        """Per run directory (relative), what its shipments cost (runs that shipped)."""

    @property
    def running(self) -> int:
        return len(self._flights)

    def submit(self, job: Job) -> None:
        self._launch(_Flight(job))

    def _launch(self, flight: _Flight) -> None:
        job = flight.job
        args = job.cell.train_args(job.path, job.resume)
        resume_from = []
        if job.resume and self.files != "shared" and is_run_dir(job.path):
            resume_from = [self._ray.put(travel.pack(job.path))]
        gen = self._task.remote(args, self.files, str(job.lock.path), job.lock.token,
                                str(job.log), resume_from, self.poll_s)
        self._flights[gen] = flight

    def wait(self) -> tuple[Job, Outcome]:
        if not self._flights:
            raise RuntimeError("no running job")
        while True:
            ready, _ = self._ray.wait(list(self._flights), num_returns=1)
            gen = ready[0]
            flight = self._flights[gen]
            try:
                shipment = self._ray.get(next(gen))
            except StopIteration:  # ended without its final shipment: cannot happen
                del self._flights[gen]
                return flight.job, Outcome(-1, "the Ray task ended without a result")
            except self._ray.exceptions.RayError as e:
                del self._flights[gen]
                outcome = self._lost(flight, e)
                if outcome is None:
                    continue  # resumed on another node
                return flight.job, outcome
            try:
                self._receive(flight, shipment)
            except (ScnError, OSError) as e:
                del self._flights[gen]
                with contextlib.suppress(Exception):
                    self._ray.cancel(gen)
                return flight.job, Outcome(-1, f"cannot install the run shipped from "
                                               f"{shipment.where}: {e}")
            if shipment.final:
                del self._flights[gen]
                note = f"{flight.lost} lost node(s) survived" if flight.lost else ""
                return flight.job, Outcome(shipment.returncode, shipment.error, note)

    def _receive(self, flight: _Flight, shipment: travel.Shipment) -> None:
        """Install a shipment: the files into the run directory, the output onto its log."""
        start = time.perf_counter()
        travel.install(flight.job.path, shipment.archive)
        if shipment.log:
            with open(flight.job.log, "ab") as log:
                log.write(shipment.log)
        t = flight.traffic
        if shipment.archive or shipment.log:  # else trained in place, or nothing new
            t.shipments += 1
            t.bytes += len(shipment.archive) + len(shipment.log)
            t.pack_s += shipment.pack_s
            t.install_s += time.perf_counter() - start
            self.traffic[flight.job.cell.run_dir] = t
        if shipment.final and t.shipments:
            with open(flight.job.log, "ab") as log:
                log.write(f"== shipped from {shipment.where}: {t.line()}\n".encode())

    def _lost(self, flight: _Flight, e: Exception) -> Outcome | None:
        """A task that raised: resume it elsewhere if its node was lost, else its Outcome."""
        job, ex = flight.job, self._ray.exceptions
        why = raylink.describe(e)
        lost = isinstance(e, (ex.NodeDiedError, ex.WorkerCrashedError, ex.ObjectLostError))
        if not lost or flight.lost >= self.node_retries:
            if not lost:
                why += (" (every Ray node needs scn and the extras of its runs: the cluster's "
                        "image, or a runtime_env; docs/usage.md, 'Ray cluster')")
            return Outcome(-1, f"Ray task failed: {why}")
        flight.lost += 1
        job.resume = is_run_dir(job.path)  # from the last checkpoint shipped (or from scratch)
        with open(job.log, "ab") as log:
            log.write(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} the node training this run "
                      f"was lost ({why}); {'resuming' if job.resume else 'restarting'} it on "
                      "another node\n".encode())
        self._launch(flight)
        return None

    def close(self) -> None:
        for gen in self._flights:
            with contextlib.suppress(Exception):
                self._ray.cancel(gen)
        self._flights = {}
        if self._owns:
            raylink.shutdown()
            self._owns = False
