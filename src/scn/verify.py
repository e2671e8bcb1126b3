"""``scn verify RUN_DIR``: replay the beginning of a recorded run and compare it with the record.

A run's logs and checkpoints are a function of its config and seed, and of the environment it ran
in (``scn.provenance``). Replaying its first iterations from ``config.json`` into a temporary
directory (``scn.trainers.base.train_first``: the same learner with the same budget, stopped
early; nothing is written into the run directory) and comparing what the replay logs with what
the run logged says whether this install reproduces it. Compared, for the replayed iterations:

* ``progress.csv``'s rows, every column both logs have but the timings (``sps``, ``wall_s``);
* ``episodes.csv``'s rows up to the env step the last replayed iteration ended at;
* the learner's whole state (parameters, optimiser, normalisers, random streams, the envs'
  episodes in progress) against a checkpoint the run kept at that iteration, if it kept one
  (a run keeps its last few, an archived run none);
* after a replay of the whole run (``all_iterations``), ``policy.scn`` and ``summary.json``
  (less its timings) too.

Each comparison reports where it first differs (row and column, or the state entry and the first
differing element), and the entries of the recorded environment that differ from this one, which
is usually why. Text logs are compared as written (``repr`` of each float): identical means equal
to the bit.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from scn import provenance, rundir
from scn.errors import ScnError
from scn.trainers.base import RunSpec, config_doc, get_trainer, train_first

TIMINGS = ("sps", "wall_s")
"""``progress.csv``'s columns that time an iteration: never compared."""
SUMMARY_TIMINGS = ("wall_time_s", "steps_per_second")
STATE_TIMINGS = ("wall",)
"""Checkpoint state entries that time the run (the lifecycle's wall clock)."""


SAME, DIFFERS, NOT_COMPARED = "same", "differs", "not compared"


@dataclass(frozen=True)
class Comparison:
    """One comparison: ``same``, ``differs`` (``what`` says where it first diverges) or ``not
    compared`` (``what`` says why)."""

    status: str
    what: str


@dataclass
class Verification:
    """What ``verify`` compared and found; ``identical`` when no comparison found a difference."""

    run_dir: str
    iterations: int
    """Iterations replayed (from the first)."""
    recorded_iterations: int
    """``progress.csv``'s rows in the run."""
    counter: str = "iteration"
    """What the trainer calls an iteration (ES: ``generation``)."""
    comparisons: list[Comparison] = field(default_factory=list)
    """In the order they were made."""
    environment: list[str] = field(default_factory=list)
    """Recorded code and environment entries that differ from this process's."""

    def add(self, status: str, what: str) -> None:
        self.comparisons.append(Comparison(status, what))

    def check(self, found: str | None, differs: str, same: str) -> None:
        """``differs`` (formatted with ``found``) when a comparison found a difference, else
        ``same``."""
        if found:
            self.add(DIFFERS, differs.format(found=found))
        else:
            self.add(SAME, same)

    @property
    def differences(self) -> list[str]:
        return [c.what for c in self.comparisons if c.status == DIFFERS]

    @property
    def identical(self) -> bool:
        return not self.differences


# -- rebuilding the run from its config ---------------------------------------------------------
def _tuples(v: Any) -> Any:
    """JSON lists back to the tuples the config dataclasses hold."""
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def replay_spec(config: dict[str, Any], where: str) -> tuple[RunSpec, Any]:
    """``(RunSpec, trainer config)`` that ``train`` writes ``config`` for; a ScnError when this
    version of scn cannot (an unknown trainer, a setting it no longer has, a malformed field)."""
    algo = config.get("algo")
    if not isinstance(algo, str):
        raise ScnError(f"{where}: config.json names no algo")
    trainer = get_trainer(algo)
    block = config.get(algo)
    if not isinstance(block, dict):
        raise ScnError(f"{where}: config.json has no {algo} settings")
    names = {f.name for f in fields(trainer.config)}
    unknown = sorted(set(block) - names)
    if unknown:
        raise ScnError(f"{where} was trained with {algo} settings this version of scn does not "
                       f"have ({', '.join(unknown)}): verify it with the code that made it "
                       f"(config.json's git_commit {config.get('git_commit')})")
    spec_names = [f.name for f in fields(RunSpec)]
    try:
        run = RunSpec(**{k: config[k] for k in spec_names if k in config})
        cfg = trainer.config(**{k: _tuples(v) for k, v in block.items()})
    except TypeError as e:  # a required field missing, or one of the wrong kind
        raise ScnError(f"{where}: config.json does not describe a run ({e})") from e
    except ScnError as e:  # a value out of range
        raise ScnError(f"{where}: config.json: {e}") from e
    expected = json.loads(json.dumps(config_doc(trainer, run, cfg)))
    defaults = json.loads(json.dumps(config_doc(trainer, run, trainer.config())))
    diff = rundir.config_diff(config, expected, defaults)
    if diff:
        raise ScnError(f"{where}: its config.json does not round-trip through this version of "
                       f"scn ({', '.join(diff[:3])}); verify it with the code that made it")
    return run, cfg


# -- comparisons --------------------------------------------------------------------------------
def first_difference(recorded: Any, replayed: Any, path: str = "") -> str | None:
    """Where two decoded documents (dicts, lists, arrays, numbers, strings) first differ:
    ``path: what`` (None when they are equal to the bit; NaN equals NaN)."""
    where = path or "the document"
    if isinstance(recorded, dict) and isinstance(replayed, dict):
        for key in [*recorded, *(k for k in replayed if k not in recorded)]:
            sub = f"{path}.{key}" if path else str(key)
            if key not in recorded or key not in replayed:
                return f"{sub}: only in the {'replay' if key not in recorded else 'record'}"
            found = first_difference(recorded[key], replayed[key], sub)
            if found:
                return found
        return None
    if isinstance(recorded, list | tuple) and isinstance(replayed, list | tuple):
        if len(recorded) != len(replayed):
            return f"{where}: {len(recorded)} entries recorded, {len(replayed)} replayed"
        for i, (a, b) in enumerate(zip(recorded, replayed, strict=True)):
            found = first_difference(a, b, f"{path}[{i}]")
            if found:
                return found
        return None
    if isinstance(recorded, np.ndarray) or isinstance(replayed, np.ndarray):
        return _array_difference(np.asarray(recorded), np.asarray(replayed), where)
    if isinstance(recorded, float) and isinstance(replayed, float) and np.isnan(recorded) \
            and np.isnan(replayed):
        return None
    if type(recorded) is not type(replayed) or recorded != replayed:
        return f"{where}: {recorded!r} recorded, {replayed!r} replayed"
    return None


def _array_difference(a: np.ndarray, b: np.ndarray, where: str) -> str | None:
    if a.shape != b.shape or a.dtype != b.dtype:
        return (f"{where}: {a.dtype}{list(a.shape)} recorded, {b.dtype}{list(b.shape)} "
                "replayed")
    same = (a == b) | ((a != a) & (b != b)) if a.dtype.kind in "fc" else a == b
    if np.all(same):
        return None
    bad = np.argwhere(~np.asarray(same))
    at = tuple(int(i) for i in bad[0])
    return (f"{where}: {len(bad)} of {a.size} elements differ, the first at {list(at)} "
            f"({a[at].item()!r} recorded, {b[at].item()!r} replayed)")


def _rows_difference(name: str, recorded: list[dict], replayed: list[dict],
                     columns: list[str], label) -> str | None:
    """The first row of two logs whose ``columns`` differ, as ``name row N (label): ...``."""
    for i, (a, b) in enumerate(zip(recorded, replayed, strict=False)):
        bad = [c for c in columns if a.get(c) != b.get(c)]
        if bad:
            c = bad[0]
            more = f" (and {len(bad) - 1} more column{'s' * (len(bad) > 2)})" if len(bad) > 1 \
                else ""
            return (f"{name} first differs at row {i + 1} ({label(a)}): {c} {a.get(c)} "
                    f"recorded, {b.get(c)} replayed{more}")
    if len(recorded) != len(replayed):
        return f"{name}: {len(recorded)} rows recorded, {len(replayed)} replayed"
    return None


def compare_progress(recorded: list[dict], replayed: list[dict], counter: str,
                     out: Verification) -> None:
    """The replayed iterations' ``progress.csv`` rows against the first recorded ones."""
    if not replayed:
        out.add(DIFFERS, "progress.csv: the replay logged no iteration")
        return
    rec_cols, rep_cols = list(recorded[0]), list(replayed[0])
    columns = [c for c in rec_cols if c in rep_cols and c not in TIMINGS]
    only = sorted((set(rec_cols) ^ set(rep_cols)) - set(TIMINGS))
    if only:
        out.add(NOT_COMPARED, f"progress.csv columns in one log only: {', '.join(only)}")
    found = _rows_difference("progress.csv", recorded[:len(replayed)], replayed, columns,
                             lambda row: f"{counter} {row.get(counter)}")
    out.check(found, "{found}", f"progress.csv rows 1-{len(replayed)}: identical "
              f"({len(columns)} columns; {', '.join(TIMINGS)} not compared)")


def compare_episodes(recorded: list[dict], replayed: list[dict], until: int,
                     out: Verification) -> None:
    """``episodes.csv``'s rows that ended by env step ``until`` (the last replayed iteration's
    end) against the replay's."""
    kept = [r for r in recorded if _number(r.get("timesteps")) <= until]
    columns = list(rundir.EPISODE_FIELDS)
    found = _rows_difference("episodes.csv", kept, replayed, columns,
                             lambda row: f"the episode that ended at step {row.get('timesteps')}")
    out.check(found, "{found}", f"episodes.csv: the {len(replayed)} episodes that ended by step "
              f"{until:,}: identical")


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("inf")


def recorded_checkpoint(run_dir: Path, iteration: int) -> tuple[dict | None, list[int]]:
    """The run's intact checkpoint at ``iteration`` (None if it kept none there), and the
    iterations of those it kept."""
    found, kept = None, []
    for path in sorted((run_dir / rundir.CHECKPOINTS).glob("*.ckpt")):
        try:
            doc = rundir.read_checkpoint(path)
            state = doc["state"]  # "generation": ES checkpoints from before the trainer contract
            at = int(state["iteration"] if "iteration" in state else state["generation"])
        except (ScnError, KeyError, TypeError, ValueError):
            continue
        kept.append(at)
        if at == iteration and found is None:
            found = doc
    return found, sorted(set(kept))


def _untimed(state: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in state.items() if k not in STATE_TIMINGS}


def compare_state(run_dir: Path, replay_dir: Path, iteration: int, out: Verification) -> None:
    """The learner's state after ``iteration`` iterations against the run's checkpoint there."""
    recorded, kept = recorded_checkpoint(run_dir, iteration)
    if recorded is None:
        at = (f"{', '.join(map(str, kept))}: --iterations {kept[0]} compares the state there"
              if kept else "none; an archived run keeps none")
        out.add(NOT_COMPARED, f"parameters: the run kept no checkpoint at {out.counter} "
                f"{iteration} (it kept them at {at}); only the logs were compared")
        return
    replayed = rundir.read_checkpoint(replay_dir / rundir.CHECKPOINTS / "final.ckpt")
    found = (first_difference(recorded["timesteps"], replayed["timesteps"], "timesteps")
             or first_difference(_untimed(recorded["state"]), _untimed(replayed["state"]),
                                 "state"))
    out.check(found, f"checkpoint at {out.counter} {iteration} first differs at {{found}}",
              f"checkpoint at {out.counter} {iteration}: identical (parameters, optimiser and the "
              f"rest of the state: {', '.join(_untimed(recorded['state']))})")


def compare_end(run_dir: Path, replay_dir: Path, out: Verification) -> None:
    """After a whole replay: ``policy.scn`` (less the scn version and checksum) and
    ``summary.json`` (less its timings)."""
    from scn.policies import read_policy_file

    policy = run_dir / rundir.POLICY
    if policy.is_file():
        rec, rep = (read_policy_file(p)[3] for p in (policy, replay_dir / rundir.POLICY))
        drop = ("scn_version", "sha256")
        found = first_difference({k: v for k, v in rec.items() if k not in drop},
                                 {k: v for k, v in rep.items() if k not in drop}, "policy")
        out.check(found, "policy.scn first differs at {found}", "policy.scn: identical")
    else:
        out.add(NOT_COMPARED, "policy.scn: the run has none")
    summary = rundir.read_summary(run_dir)
    if summary is None:
        out.add(NOT_COMPARED, "summary.json: the run has none (not finished)")
        return
    rep_summary = rundir.read_summary(replay_dir)
    found = first_difference({k: v for k, v in summary.items() if k not in SUMMARY_TIMINGS},
                             {k: v for k, v in rep_summary.items() if k not in SUMMARY_TIMINGS},
                             "summary")
    out.check(found, "summary.json first differs at {found}",
              f"summary.json: identical ({', '.join(SUMMARY_TIMINGS)} not compared)")


def environment_differences(config: dict[str, Any]) -> list[str]:
    """The recorded code and environment entries that differ from this process's."""
    from scn import __version__
    from scn.rundir import git_commit

    found = [f"{k} {config.get(k)} there, {now} now"
             for k, now in (("scn_version", __version__), ("git_commit", git_commit()))
             if config.get(k) != now]
    if not isinstance(config.get(provenance.KEY), dict):
        return [*found, "environment not recorded (the run predates the record): library "
                "versions and CPU unknown"]
    found += provenance.environment_diff(config[provenance.KEY], provenance.environment())
    for other in config.get(provenance.RESUMED) or []:
        found.append("the run was resumed in another environment too ("
                     + ", ".join(provenance.environment_diff(config[provenance.KEY], other))
                     + "): its later iterations may have other numbers")
    return found


# -- the whole verification ---------------------------------------------------------------------
def verify(run_dir: str | Path, iterations: int = 3, all_iterations: bool = False
           ) -> Verification:
    """Replay the first ``iterations`` iterations of the run in ``run_dir`` (all of them with
    ``all_iterations``) in a temporary directory and compare them with the record.

    Raises:
        ScnError: not a run directory, a config this scn cannot replay, no logged iteration,
            an env whose simulator is not installed (before anything is replayed).
    """
    path = Path(run_dir)
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ScnError(f"--iterations must be at least 1, got {iterations!r}")
    config = rundir.read_config(path)
    run, cfg = replay_spec(config, str(path))
    try:
        progress = rundir.read_progress(path)
        episodes = rundir.read_log_rows(path, rundir.EPISODES)
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ScnError(f"{path}: its logs cannot be read ({e})") from e
    if not progress:
        raise ScnError(f"{path} has logged no iteration yet (progress.csv): nothing to verify")
    n = len(progress) if all_iterations else min(iterations, len(progress))
    trainer = get_trainer(config["algo"])
    out = Verification(str(path), n, len(progress), trainer.counter)
    out.environment = environment_differences(config)
    with tempfile.TemporaryDirectory(prefix="scn-verify-") as tmp:
        replay_dir = Path(tmp) / "replay"
        train_first(run, cfg, replay_dir, n)
        replayed = rundir.read_progress(replay_dir)
        compare_progress(progress, replayed, trainer.counter, out)
        until = int(_number(replayed[-1]["timesteps"])) if replayed else 0
        compare_episodes(episodes, rundir.read_log_rows(replay_dir, rundir.EPISODES), until, out)
        compare_state(path, replay_dir, n, out)
        if n == len(progress):
            compare_end(path, replay_dir, out)
    return out


def report_lines(v: Verification) -> list[str]:
    """``scn verify``'s text: what was replayed, each comparison, the environment, the verdict."""
    of = "all" if v.iterations == v.recorded_iterations else f"the first {v.iterations}"
    lines = [f"{v.run_dir}: replayed {of} of its {v.recorded_iterations} {v.counter}s in a "
             "temporary directory"]
    lines += [f"  {c.status.upper() if c.status == DIFFERS else c.status}: {c.what}"
              for c in v.comparisons]
    if v.environment:
        lines.append("  recorded environment differs from this one: " + "; ".join(v.environment))
    else:
        lines.append("  recorded environment: the same as this one")
    lines.append("identical" if v.identical else "differs")
    return lines
