"""Sweeps: a grid of training runs plus the test-time evaluations that read them (DESIGN section 3).

A ``Sweep`` is a tuple of ``Cell`` s (one training run each: algo, env, policy spec, seed, budget,
trainer config) and a tuple of ``Evaluation`` s (a trained run, or two summed into a pseudo-SCN,
played under test-time noise or with one SCN stream). Under a runs directory ``RUNS``::

    RUNS/sweep.json                            the manifest (written first)
    RUNS/<env>/<algo>/<policy>/seed-<n>/       one run directory per cell
    RUNS/<env>/<algo>/<policy>/seed-<n>.log    its stdout/stderr, appended per attempt
    RUNS/<env>/<algo>/<policy>/seed-<n>.lock   exists while a sweep trains it
    RUNS/evals/<env>/<algo>/<label>/seed-<n>/<module>_<noise>_<std>.json   one per evaluation

(``/`` in env ids becomes ``_``.) The manifest ``sweep.json``::

    {"format": "scn-sweep", "version": 1, "experiment": NAME, "description": TEXT,
     "cells": [{"path": "<env>/<algo>/<policy>/seed-<n>", "algo", "env_id", "policy", "seed",
                "total_timesteps", "checkpoint_every", "backend", "config": {trainer config},
                "status": "finished" | "failed" | "busy", "error": WHY}, ...],
     "evaluations": [{"path": "evals/.../<module>_<noise>_<std>.json", "kind": "run" | "pseudo",
                      "label", "env_id", "algo", "seed", "module", "noise", "noise_std",
                      "episodes", "eval_seed", "sources": [run paths], "status", "error"}, ...]}

(``status`` / ``error`` are recorded at the end of a sweep, for the entries it handled; paths
are relative to ``RUNS``.) Each evaluation file holds exactly ``env_id, algo, policy`` (the label:
the spec, or ``pseudo-scn-W``), ``seed`` (the training seed), ``module, noise, noise_std,
episodes, mean_return, std_return, returns`` and ``sources`` (run paths).

Running a sweep is idempotent: a run whose ``summary.json`` exists is skipped, one with a
matching ``config.json`` is resumed from its last checkpoint (a run with none yet starts again
from its first step), a missing one is started; existing evaluation files are kept. A run
directory that is not ours (corrupt ``config.json``, other settings, files without a config) is
reported and left untouched. Each run trains in its own process
(``python -m scn.cli train ...``), so a crash takes down that run only; one failed run is reported
with its error line and the others go on, and the sweep ends with a ``ScnError`` naming the failed
runs. Killing a sweep loses at most each run's work since its last checkpoint.

Two sweeps sharing a runs directory never train the same run at once: the driver holds an
exclusive ``flock`` on ``seed-<n>.lock`` while the run trains (the local executor's training
process inherits it, so it stays held if only the driver dies). The kernel drops the lock of a
dead process, so a stale lock file is simply taken over; a run locked by a live process is
reported as ``busy`` and left to its owner.

Executors share one small interface (``slots``, ``running``, ``submit``, ``wait``, ``close``):
``LocalExecutor`` (worker subprocesses on this machine) and ``RayExecutor`` (one Ray task per run,
each starting the same subprocess on a Ray node; the runs directory must be on a file system every
node sees). Evaluations are cheap and run in the driver once training is over.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import socket
import subprocess
import sys
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from scn.errors import ScnError, require
from scn.rundir import config_diff
from scn.fileio import atomic_write
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig, RunSpec

Algo = Literal["ppo", "es"]
Module = Literal["full", "linear", "nonlinear"]
Noise = Literal["none", "action", "obs"]
ALGOS: tuple[str, ...] = ("ppo", "es")
MANIFEST = "sweep.json"
MANIFEST_FORMAT = "scn-sweep"

Echo = Callable[[str], None]


def _echo(line: str) -> None:
    print(line, flush=True)


def env_dirname(env_id: str) -> str:
    """The directory name of an env id (``ALE/Pong-v5`` -> ``ALE_Pong-v5``)."""
    return env_id.replace("/", "_")


def _default_config(algo: str) -> PPOConfig | ESConfig:
    return PPOConfig() if algo == "ppo" else ESConfig()


def with_overrides(base: PPOConfig | ESConfig, overrides: Mapping[str, Any]):
    """``base`` with some fields replaced; an unknown field name is a ScnError."""
    names = {f.name for f in fields(base)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ScnError(f"{type(base).__name__} has no field(s) {', '.join(unknown)}: accepted: "
                       f"{', '.join(sorted(names))}")
    return replace(base, **overrides)


def non_default_fields(cfg: PPOConfig | ESConfig) -> dict[str, Any]:
    """The fields of a config that differ from its class defaults (the user's overrides)."""
    out = {}
    for f in fields(cfg):
        default = f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
        if getattr(cfg, f.name) != default:
            out[f.name] = getattr(cfg, f.name)
    return out


# -- the grid ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """One training run of a sweep.

    ``config`` is the trainer's config (``PPOConfig`` for ``ppo``, ``ESConfig`` for ``es``), or a
    mapping of field overrides on its defaults, or None for the defaults; it is always stored as
    the config dataclass.
    """

    algo: Algo
    env_id: str
    policy: str
    seed: int
    total_timesteps: int
    config: PPOConfig | ESConfig | Mapping[str, Any] | None = None
    checkpoint_every: int = 10
    backend: Literal["gymnasium", "envpool", "jax"] = "gymnasium"

    def __post_init__(self):
        from scn.policies import parse_spec

        if self.algo not in ALGOS:
            raise ScnError(f"unknown algo {self.algo!r} in a sweep: accepted: {', '.join(ALGOS)}")
        default = _default_config(self.algo)
        cfg = self.config
        if cfg is None:
            cfg = default
        elif isinstance(cfg, Mapping):
            cfg = with_overrides(default, cfg)
        elif type(cfg) is not type(default):
            raise ScnError(f"a {self.algo} cell takes a {type(default).__name__}, got "
                           f"{type(cfg).__name__}")
        object.__setattr__(self, "config", cfg)
        if self.total_timesteps < 1:
            raise ScnError(f"the budget must be positive, got {self.total_timesteps} steps")
        if self.seed < 0:
            raise ScnError(f"seeds must be non-negative, got {self.seed}")
        if self.checkpoint_every < 1:
            raise ScnError("--checkpoint-every must be at least 1")
        spec = parse_spec(self.policy, self.algo)
        if self.algo == "es" and spec.cnn:
            raise ScnError(f"ES has no CNN forward: {self.policy} is not available for ES")
        cfg.check()

    @property
    def run_dir(self) -> str:
        """The run directory, relative to the runs directory."""
        return f"{env_dirname(self.env_id)}/{self.algo}/{self.policy}/seed-{self.seed}"

    def run_spec(self) -> RunSpec:
        return RunSpec(self.env_id, self.policy, self.seed, self.total_timesteps, self.backend,
                       self.checkpoint_every)

    def expected_config(self) -> dict[str, Any]:
        """The ``config.json`` the trainer writes for this cell (less version and commit)."""
        doc = {"algo": self.algo, **asdict(self.run_spec()), self.algo: asdict(self.config)}
        return json.loads(json.dumps(doc))  # tuples -> lists, as read back from disk

    def train_args(self, out: Path, resume: bool) -> list[str]:
        """``scn train`` arguments that train this cell into ``out``."""
        args = ["train", "--env", self.env_id, "--algo", self.algo, "--policy", self.policy,
                "--seed", str(self.seed), "--total-timesteps", str(self.total_timesteps),
                "--out", str(out), "--backend", self.backend,
                "--checkpoint-every", str(self.checkpoint_every), "--no-progress"]
        if resume:
            args.append("--resume")
        for name, value in non_default_fields(self.config).items():
            flag = f"--{self.algo}.{name.replace('_', '-')}"
            if isinstance(value, bool):
                args.append(flag if value else f"--{self.algo}.no-{name.replace('_', '-')}")
            else:
                args += [flag, repr(value) if isinstance(value, float) else str(value)]
        return args

    def to_json(self) -> dict[str, Any]:
        return {"algo": self.algo, "env_id": self.env_id, "policy": self.policy,
                "seed": self.seed, "total_timesteps": self.total_timesteps,
                "checkpoint_every": self.checkpoint_every, "backend": self.backend,
                "config": asdict(self.config), "path": self.run_dir}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Cell:
        try:
            return cls(d["algo"], d["env_id"], d["policy"], int(d["seed"]),
                       int(d["total_timesteps"]), dict(d.get("config") or {}),
                       int(d.get("checkpoint_every", 10)), d.get("backend", "gymnasium"))
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, ScnError):
                raise
            raise ScnError(f"malformed cell in a sweep manifest ({type(e).__name__}: {e})") from e


@dataclass(frozen=True)
class Evaluation:
    """A test-time evaluation of trained runs, written to one JSON file.

    ``kind="run"``: the policy of ``sources[0]``, optionally one SCN stream alone (``module``
    ``linear`` = SCN-L, ``nonlinear`` = SCN-N). ``kind="pseudo"``: the paper's pseudo-SCN, the sum
    of a trained ``linear`` run and a trained MLP run (``sources = (linear, mlp)``, module full).
    ``noise``: Gaussian noise of std ``noise_std`` on actions or observations (test time only);
    ``none`` has std 0. Episodes are reset with seeds ``eval_seed, eval_seed + 1, ...``.
    """

    kind: Literal["run", "pseudo"]
    sources: tuple[Cell, ...]
    module: Module = "full"
    noise: Noise = "none"
    noise_std: float = 0.0
    episodes: int = 10
    eval_seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "sources", tuple(self.sources))
        object.__setattr__(self, "noise_std", float(self.noise_std))
        if self.kind not in ("run", "pseudo"):
            raise ScnError(f"unknown evaluation kind {self.kind!r}: accepted: run, pseudo")
        if self.module not in ("full", "linear", "nonlinear"):
            raise ScnError(f"unknown module {self.module!r}: accepted: full, linear, nonlinear")
        if self.noise not in ("none", "action", "obs"):
            raise ScnError(f"unknown noise {self.noise!r}: accepted: none, action, obs")
        if not math.isfinite(self.noise_std) or self.noise_std < 0:
            raise ScnError(f"noise std must be non-negative, got {self.noise_std}")
        if (self.noise == "none") != (self.noise_std == 0):
            raise ScnError("noise 'none' has std 0, and a noise std of 0 is noise 'none'")
        if self.episodes < 1:
            raise ScnError(f"evaluations need at least 1 episode, got {self.episodes}")
        if self.eval_seed < 0:
            raise ScnError("the evaluation seed must be non-negative")
        if self.kind == "run" and len(self.sources) != 1:
            raise ScnError("a 'run' evaluation reads exactly one run")
        if self.kind == "pseudo":
            if len(self.sources) != 2 or self.module != "full":
                raise ScnError("a pseudo-SCN evaluation sums two runs (linear, mlp), module full")
            lin, mlp = self.sources
            if lin.policy != "linear" or not mlp.policy.startswith("mlp-"):
                raise ScnError(f"pseudo-SCN sums a linear run and an mlp run, got {lin.policy} "
                               f"and {mlp.policy}")
            if (lin.env_id, lin.algo, lin.seed) != (mlp.env_id, mlp.algo, mlp.seed):
                raise ScnError("the two runs of a pseudo-SCN must share env, algo and seed")

    @property
    def env_id(self) -> str:
        return self.sources[0].env_id

    @property
    def algo(self) -> str:
        return self.sources[0].algo

    @property
    def seed(self) -> int:
        """The training seed of the source runs."""
        return self.sources[0].seed

    @property
    def label(self) -> str:
        """The run's policy spec, or ``pseudo-scn-W`` for linear + ``mlp-W``."""
        if self.kind == "run":
            return self.sources[0].policy
        return "pseudo-scn-" + self.sources[1].policy.removeprefix("mlp-")

    @property
    def output(self) -> str:
        """The JSON file, relative to the runs directory."""
        return (f"evals/{env_dirname(self.env_id)}/{self.algo}/{self.label}/seed-{self.seed}/"
                f"{self.module}_{self.noise}_{self.noise_std:g}.json")

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "label": self.label, "env_id": self.env_id,
                "algo": self.algo, "seed": self.seed, "module": self.module,
                "noise": self.noise, "noise_std": self.noise_std, "episodes": self.episodes,
                "eval_seed": self.eval_seed, "sources": [c.run_dir for c in self.sources],
                "path": self.output}

    @classmethod
    def from_json(cls, d: Mapping[str, Any], cells: Mapping[str, Cell]) -> Evaluation:
        try:
            sources = tuple(cells[s] for s in d["sources"])
            return cls(d["kind"], sources, d.get("module", "full"), d.get("noise", "none"),
                       float(d.get("noise_std", 0.0)), int(d.get("episodes", 10)),
                       int(d.get("eval_seed", 0)))
        except KeyError as e:
            raise ScnError(f"malformed evaluation in a sweep manifest (missing {e})") from e
        except (TypeError, ValueError) as e:
            if isinstance(e, ScnError):
                raise
            raise ScnError(f"malformed evaluation in a sweep manifest ({e})") from e


@dataclass(frozen=True)
class Sweep:
    """A named grid of cells and the evaluations that read them."""

    name: str
    cells: tuple[Cell, ...]
    evaluations: tuple[Evaluation, ...] = ()
    description: str = ""

    def __post_init__(self):
        object.__setattr__(self, "cells", _dedupe(self.cells, lambda c: c.run_dir, "run"))
        object.__setattr__(self, "evaluations",
                           _dedupe(self.evaluations, lambda e: e.output, "evaluation"))
        if not self.cells:
            raise ScnError(f"empty grid: sweep {self.name!r} has no runs (check --seeds, --envs, "
                           "--algos and --policies)")
        known = set(self.cells)
        for ev in self.evaluations:
            missing = [c.run_dir for c in ev.sources if c not in known]
            if missing:
                raise ScnError(f"evaluation {ev.output} reads runs outside the sweep: "
                               f"{', '.join(missing)}")

    def to_json(self, status: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
        """The manifest. ``status``: extra keys per path (``status``, ``error``) to record."""
        status = status or {}
        return {"format": MANIFEST_FORMAT, "version": 1, "experiment": self.name,
                "description": self.description,
                "cells": [{**c.to_json(), **status.get(c.run_dir, {})} for c in self.cells],
                "evaluations": [{**e.to_json(), **status.get(e.output, {})}
                                for e in self.evaluations]}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Sweep:
        if not isinstance(d, Mapping) or d.get("format") != MANIFEST_FORMAT:
            raise ScnError("not an scn sweep manifest")
        cells = tuple(Cell.from_json(c) for c in d.get("cells", ()))
        by_dir = {c.run_dir: c for c in cells}
        evals = tuple(Evaluation.from_json(e, by_dir) for e in d.get("evaluations", ()))
        return cls(str(d.get("experiment", "")), cells, evals, str(d.get("description", "")))


def _dedupe(items, key, what: str) -> tuple:
    seen: dict[str, Any] = {}
    for item in items:
        k = key(item)
        if k in seen and seen[k] != item:
            raise ScnError(f"two different {what}s of the sweep share {k}")
        seen.setdefault(k, item)
    return tuple(seen.values())


def load_manifest(runs_dir: str | os.PathLike) -> Sweep:
    """The sweep described by ``RUNS/sweep.json``."""
    path = Path(runs_dir) / MANIFEST
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError as e:
        raise ScnError(f"{runs_dir} has no {MANIFEST}: not a sweep's runs directory") from e
    except (OSError, json.JSONDecodeError) as e:
        raise ScnError(f"{path} is corrupt ({e}); nothing was changed") from e
    try:
        return Sweep.from_json(doc)
    except ScnError as e:
        raise ScnError(f"{path}: {e}") from e


def write_manifest(sweep: Sweep, runs_dir: str | os.PathLike,
                   status: Mapping[str, Mapping[str, Any]] | None = None) -> Sweep:
    """Write ``RUNS/sweep.json``, merged with the one already there.

    Cells and evaluations already listed stay, in their order; new ones are appended; a cell with
    the run directory of a listed one replaces it. ``status`` maps a cell's or evaluation's path
    to keys recorded with it (``{"status": "failed", "error": ...}``). Returns the merged sweep.
    """
    path = Path(runs_dir) / MANIFEST
    merged, status = sweep, dict(status or {})
    if path.exists():
        old = load_manifest(runs_dir)
        # keep what earlier sweeps recorded about entries this one does not touch
        raw = json.loads(path.read_text())
        mine = {c.run_dir for c in sweep.cells} | {e.output for e in sweep.evaluations}
        for entry in [*raw.get("cells", ()), *raw.get("evaluations", ())]:
            p = entry.get("path")
            if p not in mine and p not in status:
                kept = {k: entry[k] for k in ("status", "error") if k in entry}
                if kept:
                    status[p] = kept
        name = sweep.name
        if old.name != sweep.name:
            # several experiments may share a runs directory (and their common runs): the
            # manifest names them all; a run both define must have the same settings in both
            clash = [c.run_dir for c in sweep.cells
                     if any(o.run_dir == c.run_dir and o != c for o in old.cells)]
            if clash:
                raise ScnError(f"{runs_dir} holds runs of experiment {old.name!r} with other "
                               f"settings ({', '.join(clash[:3])}): choose another --out")
            names = old.name.split("+")
            name = "+".join(names + [n for n in sweep.name.split("+") if n not in names])
        cells = {c.run_dir: c for c in old.cells}
        cells.update({c.run_dir: c for c in sweep.cells})
        evals = {e.output: e for e in old.evaluations if all(s.run_dir in cells and
                                                              cells[s.run_dir] == s
                                                              for s in e.sources)}
        evals.update({e.output: e for e in sweep.evaluations})
        merged = Sweep(name, tuple(cells.values()), tuple(evals.values()),
                       sweep.description or old.description)
    atomic_write(path, json.dumps(merged.to_json(status), indent=2).encode())
    return merged


# -- the state of a run directory --------------------------------------------------------------
@dataclass(frozen=True)
class Plan:
    """What to do with a cell's run directory: skip, start, resume, or refuse (with why)."""

    action: Literal["skip", "start", "resume", "refuse"]
    reason: str = ""


def plan_run(cell: Cell, path: Path) -> Plan:
    """Decide from the directory alone; never changes anything but an empty leftover dir."""
    if not path.exists():
        return Plan("start")
    if not path.is_dir():
        return Plan("refuse", "exists and is not a directory; left as is")
    cfg_path = path / "config.json"
    if not cfg_path.exists():
        entries = list(path.iterdir())
        ckpt = path / "checkpoints"
        if entries == [ckpt] and ckpt.is_dir() and not any(ckpt.iterdir()):
            ckpt.rmdir()  # a run killed between creating its directory and writing config.json
            entries = []
        if not entries:
            return Plan("start")
        return Plan("refuse", "holds files but no config.json: not a run directory; left as is")
    try:
        stored = json.loads(cfg_path.read_text())
        if not isinstance(stored, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:
        return Plan("refuse", f"config.json is corrupt ({e}); left as is")
    diff = config_diff(stored, cell.expected_config())
    if diff:
        return Plan("refuse", "it was started with other settings (" + ", ".join(diff[:3]) +
                    (", ..." if len(diff) > 3 else "") + "); left as is")
    if (path / "summary.json").is_file():
        return Plan("skip")
    return Plan("resume")


# -- locks -------------------------------------------------------------------------------------
class RunLock:
    """An exclusive, non-blocking ``flock`` on ``RUN_DIR.lock`` (which records the holder's pid).

    The kernel releases it when every process holding the file descriptor has exited, so the lock
    of a killed sweep is never stale. ``acquire`` returns None when a live process holds it.
    """

    def __init__(self, path: Path, fd: int):
        self.path, self.fd = path, fd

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
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
                return cls(path, fd)
            os.close(fd)
        raise ScnError(f"could not take the lock {path}")

    @staticmethod
    def holder(path: Path) -> str:
        """Who holds it, as written by the holder (``PID HOST``), for messages."""
        try:
            return path.read_text().strip() or "another process"
        except OSError:
            return "another process"

    def release(self) -> None:
        if self.fd < 0:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        os.close(self.fd)
        self.fd = -1


# -- executors ---------------------------------------------------------------------------------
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


@dataclass(frozen=True)
class Outcome:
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


# Linux: start ``scn.cli`` in a process that dies with the one that started it (a Ray worker
# killed by a cancelled task or an ended job takes its training process along). Set in the
# child, then exec'd, rather than with ``preexec_fn``, which is unsafe in threaded workers.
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


def _log_header(log, args: list[str]) -> None:
    log.write(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()}: scn "
              f"{' '.join(args)}\n".encode())
    log.flush()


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


class LocalExecutor(Executor):
    """``workers`` training subprocesses at a time on this machine (default: one per CPU)."""

    def __init__(self, workers: int | None = None):
        self.slots = workers if workers is not None else os.cpu_count() or 1
        if self.slots < 1:
            raise ScnError(f"--workers must be at least 1, got {self.slots}")
        self._procs: dict[subprocess.Popen, tuple[Job, Any]] = {}

    @property
    def running(self) -> int:
        return len(self._procs)

    def submit(self, job: Job) -> None:
        args = job.cell.train_args(job.path, job.resume)
        log = open(job.log, "ab")  # noqa: SIM115 (closed in wait/close)
        _log_header(log, args)
        # the child inherits the run's lock, which stays held while it trains
        proc = subprocess.Popen(train_command(args), stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                pass_fds=(job.lock.fd,))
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
    ``"auto"`` or ``"HOST:PORT"`` joins a running cluster. A ``HOST:PORT`` that does not accept a
    connection within ``connect_timeout`` seconds is a ScnError. ``workers`` defaults to the
    cluster's CPU count.
    """

    def __init__(self, workers: int | None = None, address: str | None = None,
                 connect_timeout: float = 10.0):
        if workers is not None and workers < 1:
            raise ScnError(f"--workers must be at least 1, got {workers}")
        require("ray", "ray", "--executor ray")
        from scn.trainers.ray_evaluator import _check_reachable

        if address not in (None, "auto"):
            _check_reachable(address, connect_timeout)
        import ray

        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            try:
                if address is None:
                    ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False,
                             log_to_driver=False, configure_logging=False)
                else:
                    ray.init(address=address, log_to_driver=False, configure_logging=False)
            except (ConnectionError, RuntimeError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise ScnError(f"cannot join the Ray cluster at {address!r}: {first} (start one "
                               "with 'ray start --head', or leave out --ray-address to start a "
                               "local Ray)") from e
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
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            return job, Outcome(-1, f"Ray task failed: {first}")
        return job, Outcome(rc, err)

    def close(self) -> None:
        for ref in self._refs:
            with contextlib.suppress(Exception):
                self._ray.cancel(ref, force=True)
        self._refs = {}
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


def make_executor(kind: str, workers: int | None = None, ray_address: str | None = None
                  ) -> Executor:
    """``local`` or ``ray`` (``ray_address``: None starts a local Ray, ``auto`` joins one)."""
    if kind == "local":
        if ray_address is not None:
            raise ScnError("--ray-address needs --executor ray")
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(workers, ray_address)
    raise ScnError(f"unknown executor {kind!r}: accepted: local, ray")


# -- running a sweep ---------------------------------------------------------------------------
@dataclass
class SweepResult:
    """Counts and failures of one ``run_sweep`` call."""

    runs: int = 0
    done: int = 0
    resumed: int = 0
    skipped: int = 0
    busy: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)  # (run dir, why)
    evals_written: int = 0
    evals_skipped: int = 0
    evals_waiting: int = 0
    evals_failed: list[tuple[str, str]] = field(default_factory=list)  # (output, why)

    @property
    def ok(self) -> bool:
        return not self.failed and not self.evals_failed

    def summary_line(self, name: str) -> str:
        line = (f"sweep {name}: {self.runs} runs: {self.done} done, {self.resumed} resumed, "
                f"{self.skipped} skipped, {self.busy} busy, {len(self.failed)} failed")
        n_evals = (self.evals_written + self.evals_skipped + self.evals_waiting +
                   len(self.evals_failed))
        if n_evals:
            line += (f"; {n_evals} evaluations: {self.evals_written} written, "
                     f"{self.evals_skipped} skipped, {self.evals_waiting} waiting for their "
                     f"runs, {len(self.evals_failed)} failed")
        return line

    def raise_for_failures(self) -> None:
        """A ScnError naming every failed run and evaluation (none: returns)."""
        if self.ok:
            return
        parts = []
        if self.failed:
            parts.append(f"{len(self.failed)} of {self.runs} runs failed: " +
                         "; ".join(f"{d} ({why})" for d, why in self.failed))
        if self.evals_failed:
            parts.append(f"{len(self.evals_failed)} evaluations failed: " +
                         "; ".join(f"{o} ({why})" for o, why in self.evals_failed))
        raise ScnError(". ".join(parts) + ". Rerun the same command to retry them, once the "
                       "cause is fixed (finished runs and written evaluations are kept; nothing "
                       "was deleted)")


def run_sweep(sweep: Sweep, runs_dir: str | os.PathLike, executor: Executor,
              echo: Echo = _echo) -> SweepResult:
    """Train every cell not yet finished, then write every missing evaluation.

    Prints one line per run as it ends and a final count; returns the counts (the caller decides
    whether failures are an error: ``SweepResult.raise_for_failures``). Closes ``executor``.
    """
    root = Path(runs_dir).absolute()
    root.mkdir(parents=True, exist_ok=True)
    write_manifest(sweep, root)
    result = SweepResult(runs=len(sweep.cells))
    width = len(str(len(sweep.cells)))
    inflight: dict[int, Job] = {}

    status: dict[str, dict[str, str]] = {}

    def report(index: int, state: str, cell: Cell, detail: str = "") -> None:
        status[cell.run_dir] = ({"status": "failed", "error": detail} if state == "failed" else
                                {"status": "busy"} if state == "busy" else
                                {"status": "finished"})
        echo(f"[{index:>{width}}/{len(sweep.cells)}] {state:<8} {cell.run_dir}"
             + (f"  {detail}" if detail else ""))

    def launch(index: int, cell: Cell) -> None:
        path = root / cell.run_dir
        lock_path = path.with_name(path.name + ".lock")
        lock = RunLock.acquire(lock_path)
        if lock is None:
            result.busy += 1
            report(index, "busy", cell, f"(locked by {RunLock.holder(lock_path)}; left to it)")
            return
        plan = plan_run(cell, path)
        if plan.action in ("skip", "refuse"):
            lock.release()
            if plan.action == "skip":
                result.skipped += 1
                report(index, "skipped", cell, "(finished earlier)")
            else:
                result.failed.append((cell.run_dir, plan.reason))
                report(index, "failed", cell, plan.reason)
            return
        job = Job(index, cell, path, plan.action == "resume", path.with_name(path.name + ".log"),
                  lock)
        inflight[index] = job
        executor.submit(job)

    def finish(job: Job, outcome: Outcome) -> None:
        job.lock.release()
        wall = time.time() - job.started
        if outcome.returncode == 0 and (job.path / "summary.json").is_file():
            summary = _read_json(job.path / "summary.json")
            if job.resume:
                result.resumed += 1
            else:
                result.done += 1
            report(job.index, "resumed" if job.resume else "done", job.cell,
                   f"{wall:.0f} s, final {summary.get('final_reward', math.nan):.1f}, average "
                   f"{summary.get('average_episodic_reward', math.nan):.1f}")
        else:
            why = outcome.error or "no summary.json was written"
            result.failed.append((job.cell.run_dir, why))
            report(job.index, "failed", job.cell, why)
            echo(f"{'':>{2 * width + 12}}log: {job.log}")

    pending = deque(enumerate(sweep.cells, 1))
    try:
        while pending or executor.running:
            while pending and executor.running < executor.slots:
                launch(*pending.popleft())
            if executor.running:
                job, outcome = executor.wait()
                inflight.pop(job.index, None)
                finish(job, outcome)
    finally:
        executor.close()  # on an interrupt: stops the runs still training
        for job in inflight.values():
            job.lock.release()
    _run_evaluations(sweep, root, result, echo)
    for output, why in result.evals_failed:
        status[output] = {"status": "failed", "error": why}
    write_manifest(sweep, root, status)
    echo(result.summary_line(sweep.name))
    return result


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


# -- evaluations -------------------------------------------------------------------------------
def evaluate_one(ev: Evaluation, root: Path, cache: dict[str, Any] | None = None
                 ) -> dict[str, Any]:
    """Run one evaluation and return its JSON document (not written)."""
    from scn.evaluate import evaluate, load_run
    from scn.policies import pseudo_scn

    cache = {} if cache is None else cache

    def policy_of(cell: Cell):
        if cell.run_dir not in cache:
            cache[cell.run_dir] = load_run(root / cell.run_dir)[0]
        return cache[cell.run_dir]

    if ev.kind == "run":
        policy = policy_of(ev.sources[0])
    else:
        policy = pseudo_scn(policy_of(ev.sources[0]), policy_of(ev.sources[1]))
    std = ev.noise_std
    res = evaluate(policy, ev.env_id, ev.episodes, std if ev.noise == "action" else 0.0,
                   std if ev.noise == "obs" else 0.0, ev.module, ev.eval_seed)
    return {"env_id": ev.env_id, "algo": ev.algo, "policy": ev.label, "seed": ev.seed,
            "module": ev.module, "noise": ev.noise, "noise_std": ev.noise_std,
            "episodes": ev.episodes, "mean_return": res.mean, "std_return": res.std,
            "returns": [float(r) for r in res.returns],
            "sources": [c.run_dir for c in ev.sources]}


def _run_evaluations(sweep: Sweep, root: Path, result: SweepResult, echo: Echo) -> None:
    cache: dict[str, Any] = {}
    for ev in sweep.evaluations:
        out = root / ev.output
        if out.exists():
            result.evals_skipped += 1
            continue
        if not all((root / c.run_dir / "summary.json").is_file() for c in ev.sources):
            result.evals_waiting += 1
            continue
        try:
            doc = evaluate_one(ev, root, cache)
        except ScnError as e:
            result.evals_failed.append((ev.output, str(e)))
            echo(f"eval failed   {ev.output}: {e}")
            continue
        atomic_write(out, json.dumps(doc, indent=2).encode())
        result.evals_written += 1
        echo(f"eval written  {ev.output}: return {doc['mean_return']:.1f} +- "
             f"{doc['std_return']:.1f} over {ev.episodes} episodes")
