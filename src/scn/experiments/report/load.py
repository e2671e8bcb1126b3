"""Reading a runs directory into an ``Inventory``: the runs, the evaluations, and what was skipped.

A report must still be written when part of a sweep is broken, so nothing here raises on a bad
file: each run directory or evaluation JSON that cannot be used is kept in ``Inventory.skipped``
with the reason, and the manifest (``sweep.json``) says what was expected but is missing.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scn import rundir
from scn.errors import ScnError
from scn.experiments import metrics
from scn.experiments.report.manifest import apply_manifest

MODULES = ("full", "linear", "nonlinear")
THETA = "-theta"
"""Suffix of the algo of an ES run's unperturbed-policy view (``es-theta``, see ``theta_view``)."""
NOISES = ("none", "action", "obs")
EVALS = "evals"

Key = tuple[str, str, str]  # (env_id, algo, policy)


@dataclass
class Run:
    """One run directory as read from disk (mutable: the manifest may mark it failed)."""

    rel: str
    env_id: str
    algo: str
    policy: str
    seed: int
    total_timesteps: int | None
    status: str  # finished | incomplete | failed
    timesteps: int  # env steps reached
    steps: np.ndarray  # [episodes] env step at which each episode ended
    returns: np.ndarray  # [episodes]
    reason: str = ""
    final_value: float | None = None  # the final reward when measured apart (ES's theta_eval)
    view_of: str | None = None  # the algo of the run this is a view of (``theta_view``)
    config: dict[str, Any] = field(default_factory=dict)  # its config.json
    iteration_ends: np.ndarray = field(default_factory=lambda: np.empty(0))  # [iterations]
    """The env step at the end of each logged iteration (``progress.csv``)."""
    iteration_walls: np.ndarray = field(default_factory=lambda: np.empty(0))  # [iterations]
    """The run's wall time (s) at the end of each logged iteration (``progress.csv``; NaN where
    a row has none): the HTML report's wall-time axis."""

    @property
    def key(self) -> Key:
        return (self.env_id, self.algo, self.policy)

    @property
    def final(self) -> float:
        if self.final_value is not None:
            return self.final_value
        return metrics.final_reward(self.returns)

    @property
    def average(self) -> float:
        return metrics.average_episodic_reward(self.returns)

    @property
    def curve_average(self) -> float:
        """The mean over iterations of the 100-episode moving average (``metrics``)."""
        return metrics.curve_average(self.steps, self.returns, self.iteration_ends)


@dataclass
class Eval:
    """One evaluation JSON: a trained policy's mean test return under one module view and noise."""

    rel: str
    env_id: str
    algo: str
    policy: str
    seed: int
    module: str
    noise: str
    noise_std: float
    mean_return: float
    episodes: int | None


@dataclass
class Inventory:
    """Everything the report is made from, and everything it could not use (listed in section 8)."""

    runs: list[Run] = field(default_factory=list)
    evals: list[Eval] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (path, reason)
    missing: list[dict] = field(default_factory=list)  # manifest cells with no run dir
    missing_evals: list[dict] = field(default_factory=list)
    expected: Counter | None = None  # manifest cells per key
    unlisted: list[str] = field(default_factory=list)  # runs the manifest does not name
    notes: list[str] = field(default_factory=list)
    experiment: str | None = None

    def finished(self) -> list[Run]:
        return [r for r in self.runs if r.status == "finished"]

    def run_dirs(self) -> list[Run]:
        """The runs as directories: without the views of ES runs (``theta_view``)."""
        return [r for r in self.runs if r.view_of is None]


def _rel(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix()


def _json_object(path: Path) -> dict[str, Any]:
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict):
        raise ValueError("not a JSON object")
    return doc


def _cause(e: ScnError) -> BaseException:
    """The parse error under a ``scn.rundir`` reader's ScnError: the skip reason names it."""
    return e.__cause__ or e


def _read_config(d: Path) -> tuple[dict[str, Any], tuple[str, str, str, int, int | None]]:
    """The config and its ``(env_id, algo, policy, seed, total_timesteps)``."""
    try:
        cfg = rundir.read_config(d)
    except ScnError as e:
        cause = _cause(e)
        raise ValueError(f"corrupt {rundir.CONFIG} ({type(cause).__name__}: {cause})") from e
    try:
        total = cfg.get("total_timesteps")
        return cfg, (str(cfg["env_id"]), str(cfg["algo"]), str(cfg["policy"]), int(cfg["seed"]),
                     None if total is None else int(total))
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"corrupt {rundir.CONFIG} ({type(e).__name__}: {e})") from e


def _read_summary(d: Path) -> dict[str, Any] | None:
    try:
        return rundir.read_summary(d)
    except ScnError as e:
        cause = _cause(e)
        raise ValueError(f"corrupt {rundir.SUMMARY} ({type(cause).__name__}: {cause})") from e


def _read_episodes(d: Path, tolerate_torn_tail: bool) -> tuple[np.ndarray, np.ndarray]:
    try:
        return rundir.read_episodes(d, tolerate_torn_tail)
    except (OSError, ValueError) as e:  # the reader's message starts with the file name
        raise ValueError(f"corrupt {rundir.EPISODES} "
                         f"({str(e).removeprefix(rundir.EPISODES + ' ')})") from e


def _status(summary: dict[str, Any] | None) -> tuple[str, str]:
    """``(status, reason)``: no summary yet is incomplete, one not saying finished is failed."""
    if summary is None:
        return "incomplete", ""
    if summary.get("status") == "finished":
        return "finished", ""
    return "failed", str(summary.get("error") or f"summary status {summary.get('status')!r}")


def _reached(d: Path, summary: dict[str, Any] | None, status: str, steps: np.ndarray) -> int:
    """The env steps a run reached: a finished run's summary says; an unfinished one's last
    progress row; failing those, its last episode."""
    last_episode = int(steps[-1]) if steps.size else 0
    if status == "finished":
        try:
            return int(summary["timesteps"])
        except (KeyError, TypeError, ValueError):
            return last_episode
    progress = rundir.last_progress_timesteps(d)
    return progress if progress is not None else last_episode


def _iteration_ends(d: Path) -> tuple[np.ndarray, np.ndarray]:
    """``progress.csv``'s env steps and wall time per iteration; empty when it is missing or
    unreadable (the curve average is then NaN: a report is still written)."""
    try:
        rows = rundir.read_progress(d)
        ends = np.array([float(row["timesteps"]) for row in rows])
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError, csv.Error):
        return np.empty(0), np.empty(0)
    return ends, np.array([_number(row.get("wall_s")) for row in rows])


def _number(text: Any) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _load_run(d: Path, root: Path) -> Run:
    """Read one run directory; raises ValueError with the reason it must be skipped."""
    cfg, (env_id, algo, policy, seed, total) = _read_config(d)
    summary = _read_summary(d)
    status, reason = _status(summary)
    if rundir.log_file(d, rundir.EPISODES) is None and status == "finished":
        raise ValueError(f"finished ({rundir.SUMMARY}) but has no {rundir.EPISODES}")
    steps, rets = _read_episodes(d, tolerate_torn_tail=summary is None)
    ends, walls = _iteration_ends(d)
    return Run(_rel(d, root), env_id, algo, policy, seed, total, status,
               _reached(d, summary, status, steps), steps, rets, reason, config=cfg,
               iteration_ends=ends, iteration_walls=walls)


def theta_view(run: Run, root: Path) -> Run | None:
    """An ES run's unperturbed policy as a run of its own (algo ``es-theta``), or None.

    ES reports two things: the population's episodes (``episodes.csv``; the paper's curves and
    metrics count the training episodes, so this is the paper-comparable one) and the
    unperturbed policy ``theta``, the one that is deployed: one noise-free episode per generation
    (``progress.csv``'s ``theta_return``, at the generation's env-step count), and the final
    evaluation in ``summary.json`` (``theta_eval``: 10 episodes, not counted in the budget),
    which is this view's final reward; runs without it use the last 100 generations' episodes.
    """
    try:
        rows = rundir.read_progress(root / run.rel)
        points = [(int(float(r["timesteps"])), float(r["theta_return"])) for r in rows
                  if r.get("theta_return") not in (None, "")]
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
        return None
    if not points:
        return None
    final = None
    if run.status == "finished":
        try:
            final = float(rundir.read_summary(root / run.rel)["theta_eval"]["mean"])
        except (ScnError, KeyError, TypeError, ValueError):
            final = None
    steps, rets = (np.asarray(x, np.float64) for x in zip(*points, strict=True))
    return Run(run.rel, run.env_id, run.algo + THETA, run.policy, run.seed, run.total_timesteps,
               run.status, run.timesteps, steps, rets, run.reason, final, view_of=run.algo,
               config=run.config, iteration_ends=steps,
               iteration_walls=np.interp(steps, run.iteration_ends, run.iteration_walls)
               if run.iteration_ends.size else np.full(steps.shape, np.nan))


def _add_theta_views(inv: Inventory, root: Path) -> None:
    """Append each ES run's ``theta_view``; the manifest's expected seeds carry over."""
    views = [v for r in inv.runs if (v := theta_view(r, root)) is not None]
    inv.runs.extend(views)
    if inv.expected is not None:
        for (env_id, algo, policy), n in list(inv.expected.items()):
            if any(v.view_of == algo for v in views):
                inv.expected[(env_id, algo + THETA, policy)] = n


def _load_eval(path: Path, root: Path) -> Eval:
    """Read one evaluation JSON; raises ValueError with the reason it must be skipped."""
    try:
        doc = _json_object(path)
        module, noise = str(doc.get("module", "full")), str(doc.get("noise", "none"))
        if module not in MODULES or noise not in NOISES:
            raise ValueError(f"module {module!r} / noise {noise!r} unknown")
        std = 0.0 if noise == "none" else float(doc["noise_std"])
        mean = float(doc["mean_return"])
        ev = Eval(_rel(path, root), str(doc["env_id"]), str(doc["algo"]), str(doc["policy"]),
                  int(doc["seed"]), module, noise, std, mean,
                  None if doc.get("episodes") is None else int(doc["episodes"]))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"not an evaluation JSON ({type(e).__name__}: {e})") from e
    if not math.isfinite(std) or std < 0 or not math.isfinite(mean):
        raise ValueError(f"not an evaluation JSON (noise_std {std}, mean_return {mean})")
    return ev


def _walk(root: Path, prune: Sequence[Path]) -> Iterable[tuple[Path, list[str]]]:
    """``(directory, file names)`` below ``root``, not entering ``prune``, a run directory or a
    hidden directory (a run directory still being created is ``.NAME.tmp-PID``)."""
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        d = Path(dirpath)
        dirnames[:] = sorted(n for n in dirnames
                             if not n.startswith(".") and (d / n).resolve() not in prune)
        yield d, filenames
        if rundir.CONFIG in filenames:
            dirnames[:] = []  # a run directory: nothing below it is another run


def _load_evals(inv: Inventory, root: Path, prune: Sequence[Path]) -> None:
    seen: dict[tuple, str] = {}
    for d, files in _walk(root / EVALS, prune):
        for name in sorted(n for n in files if n.endswith(".json")):
            try:
                ev = _load_eval(d / name, root)
            except ValueError as e:
                inv.skipped.append((_rel(d / name, root), str(e)))
                continue
            k = (ev.env_id, ev.algo, ev.policy, ev.seed, ev.module, ev.noise, ev.noise_std)
            if k in seen:
                inv.skipped.append((ev.rel, f"duplicate of {seen[k]}"))
                continue
            seen[k] = ev.rel
            inv.evals.append(ev)


def _note_repeated_seeds(inv: Inventory) -> None:
    """A note per cell holding a seed more than once (e.g. two variants' runs directories under
    one root): the tables pool every copy."""
    copies: dict[Key, Counter] = {}
    for r in inv.run_dirs():
        if r.status == "finished":
            copies.setdefault(r.key, Counter())[r.seed] += 1
    for (env_id, algo, policy), seeds in copies.items():
        repeated = sorted((s, n) for s, n in seeds.items() if n > 1)
        if repeated:
            inv.notes.append(f"{env_id} {algo} {policy} has finished runs of one seed in more "
                             "than one directory, all pooled: "
                             + ", ".join(f"seed {s} x{n}" for s, n in repeated))


def load_inventory(runs_dir: Path, out_dir: Path | None = None) -> Inventory:
    """Everything ``write_report`` needs from ``runs_dir``, plus what it could not use and why."""
    root = Path(runs_dir)
    inv = Inventory()
    evals_dir = root / EVALS
    prune = [p.resolve() for p in (evals_dir, out_dir) if p is not None]
    for d, files in _walk(root, prune):
        if rundir.CONFIG not in files:
            continue
        try:
            inv.runs.append(_load_run(d, root))
        except ValueError as e:
            inv.skipped.append((_rel(d, root), str(e)))
    if evals_dir.is_dir():
        _load_evals(inv, root, prune[1:])
    apply_manifest(inv, root)
    _note_repeated_seeds(inv)
    _add_theta_views(inv, root)
    return inv
