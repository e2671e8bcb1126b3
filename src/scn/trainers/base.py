"""The trainer contract: what a run is, what a trainer provides, and the one run lifecycle.

A trainer is a module that builds a ``Learner`` (an object that runs one iteration at a time and
can save and restore its state) and one ``Trainer`` entry naming it, its config dataclass and
the env backends it supports. ``train`` does everything else, the same way for every trainer:
validate before anything is written, open or resume the run directory (``scn.rundir``), return a
finished run's summary, run iterations until the learner says it is done, log episodes and one
``progress.csv`` row per iteration, checkpoint on schedule, stop at the first non-finite
metric, save the policy and write the summary. The CLI, the sweep planner and the experiment
sets read the registry (``trainers``), so a new trainer needs nothing else:
docs/architecture.md walks through an example.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from scn.errors import ScnError
from scn.rundir import POLICY, RunDir, read_summary

Backend = Literal["gymnasium", "envpool", "jax"]
BACKENDS: tuple[str, ...] = ("gymnasium", "envpool", "jax")


@dataclass(frozen=True)
class RunSpec:
    """What to train: one cell of an experiment grid. Validated on construction."""

    env_id: str
    """A Gymnasium id, with keyword arguments for ``gymnasium.make`` if any (``Ant-v5@KEY=VALUE``,
    ``scn.envs.ids``; stored in its canonical spelling)."""
    policy: str
    seed: int
    total_timesteps: int
    backend: Backend = "gymnasium"
    """gymnasium or envpool: host vector envs; jax: a JAX-native env stepped inside XLA."""
    checkpoint_every: int = 10
    """Iterations (PPO updates, ES generations) between checkpoints; the last one is always
    checkpointed."""

    def __post_init__(self):
        if "@" in self.env_id:  # keyword arguments: one spelling, one run directory
            from scn.envs.ids import canonical_env_id

            try:
                object.__setattr__(self, "env_id", canonical_env_id(self.env_id))
            except ScnError as e:
                raise ScnError(f"env_id: {e}") from None
        if self.total_timesteps < 1:
            raise ScnError(f"total_timesteps must be positive, got {self.total_timesteps}")
        if self.seed < 0:
            raise ScnError(f"seed must be non-negative, got {self.seed}")
        if self.checkpoint_every < 1:
            raise ScnError(f"checkpoint_every must be at least 1, got {self.checkpoint_every}")
        if self.backend not in BACKENDS:
            raise ScnError(f"unknown backend {self.backend!r}: accepted: {', '.join(BACKENDS)}")


@dataclass(frozen=True)
class ProgressInfo:
    """What the progress callback gets after every iteration."""

    timesteps: int
    total: int
    sps: float  # env steps per second in this iteration
    recent_return: float | None  # mean return of the last 10 training episodes (None: none yet)


Progress = Callable[[ProgressInfo], None]

Snapshot = Callable[[Path, int, bool, Callable[[Path, dict], None]], None]
"""Called after each iteration with the run directory, the iterations done, whether the run is
done, and a function that writes the current policy file (``Learner.save_policy``): ``scn train
--capture-video`` films the policy with it (``scn.render.capture``). It must leave the learner
alone, so that training is the same with and without it; its time is left out of the run's wall
time."""


@dataclass(frozen=True)
class Iteration:
    """What one iteration (a PPO update, an ES generation) hands back to the lifecycle."""

    steps: int
    """Env steps it took, counted in the budget."""
    episodes: list[tuple[int, float, int]]
    """Finished training episodes: (env steps into this iteration at its end, return, length)."""
    metrics: dict[str, float]
    """Trainer-specific ``progress.csv`` columns; any non-finite value stops the run."""
    scalars: dict[str, float]
    """TensorBoard scalars, namespaced (``losses/...``, ``charts/...``, ``eval/...``)."""


@dataclass(frozen=True)
class Summary:
    """``summary.json``: the paper's two metrics over the run's training episodes and its cost."""

    algo: str
    env_id: str
    policy: str
    seed: int
    timesteps: int
    episodes: int
    average_episodic_reward: float  # mean return over every training episode
    final_reward: float  # mean return of the last 100 training episodes
    wall_time_s: float
    steps_per_second: float
    status: str = "finished"
    extra: Mapping[str, Any] = field(default_factory=dict)  # trainer-specific (ES: generations)

    @staticmethod
    def from_json(doc: Mapping[str, Any]) -> Summary:
        names = [f.name for f in fields(Summary) if f.name != "extra"]
        missing = [n for n in names if n not in doc and n != "status"]
        if missing:
            raise ScnError(f"summary.json lacks {', '.join(missing)}")
        return Summary(**{n: doc[n] for n in names if n in doc},
                       extra={k: v for k, v in doc.items() if k not in names})


class Learner(Protocol):
    """One trainer's state and iteration, built by ``Trainer.make_learner``.

    Building it validates everything about the run (env id, policy spec, backend) and writes
    nothing; ``train`` then calls ``start`` or ``load_state_dict``, ``iterate`` until ``done``,
    ``state_dict`` at each checkpoint, ``save_policy`` once and ``close``.
    """

    total_timesteps: int
    """The budget as it will be run (PPO: whole iterations)."""

    def done(self, iteration: int, timesteps: int) -> bool: ...

    def start(self) -> None: ...

    def iterate(self, iteration: int) -> Iteration:
        """Run iteration number ``iteration`` (0-based)."""

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (pytrees, arrays, numbers, strings)."""

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def save_policy(self, path: Path, metadata: dict[str, Any]) -> None: ...

    def summary_extra(self, iteration: int) -> dict[str, Any]:
        """Trainer-specific ``summary.json`` keys."""

    def close(self) -> None: ...


class MultiLearner(Protocol):
    """Several seeds of one cell trained together, built by ``Trainer.make_multi_learner`` from
    runs that differ in their seed alone (``train_seeds`` drives it).

    One call of ``iterate`` advances every active seed by one iteration (for JAX-native envs: one
    XLA program, ``vmap`` over the seeds). Seed ``i``'s ``state_dict(i)``, policy and summary
    are what its own ``Learner`` would have produced (equal to float tolerance), and its
    checkpoints are the single-seed learner's, so either can resume the other's run.
    """

    total_timesteps: int
    """The budget of every seed, as it will be run."""

    def done(self, index: int, iteration: int, timesteps: int) -> bool: ...

    def start(self) -> None: ...

    def iterate(self, iteration: int, active: list[bool]) -> list[Iteration | None]:
        """Iteration ``iteration`` of every seed with ``active[i]``; None for the others (whose
        state does not change)."""

    def state_dict(self, index: int) -> dict[str, Any]: ...

    def load_state_dicts(self, states: list[dict[str, Any]]) -> None: ...

    def save_policy(self, index: int, path: Path, metadata: dict[str, Any]) -> None: ...

    def summary_extra(self, index: int, iteration: int) -> dict[str, Any]: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Trainer:
    """A registry entry: everything the CLI, sweeps and experiment sets need to know."""

    name: str
    """``--algo NAME``; also the config section in ``config.json`` and the CLI's ``--NAME.*``."""
    config: type
    """Frozen dataclass of the hyperparameters; every field has a default and a docstring;
    invalid values raise ``ScnError`` in ``__post_init__``."""
    make_learner: Callable[[RunSpec, Any], Learner]
    backends: tuple[str, ...]
    """The ``RunSpec.backend`` values it supports."""
    policy_family: str
    """The policy family its specs are read in (``scn.policies.make_policy``'s ``algo``):
    ``ppo`` / ``acktr`` (stochastic heads, two hidden layers) or ``es`` (deterministic)."""
    description: str = ""
    counter: str = "iteration"
    """Name of the first ``progress.csv`` column (ES: ``generation``)."""
    make_multi_learner: Callable[[list[RunSpec], Any], MultiLearner] | None = None
    """Builds a ``MultiLearner`` for several seeds of one cell on backend ``jax`` (None: the
    trainer has none, and ``train_seeds`` trains the seeds one after another)."""
    family_defaults: Mapping[str, Any] = field(default_factory=dict, compare=False)
    """Env family name (``scn.envs.family_name``) to the config a run on an env of that family
    starts from instead of the class defaults (PPO: ``{"atari": ATARI_PPO}``, Baselines' Atari
    settings). Read through ``base_config`` only."""

    def __post_init__(self):
        if not is_dataclass(self.config):
            raise ScnError(f"trainer {self.name!r}: config must be a dataclass")
        unknown = sorted(set(self.backends) - set(BACKENDS))
        if unknown:
            raise ScnError(f"trainer {self.name!r}: unknown backends {', '.join(unknown)}")
        wrong = sorted(f for f, c in self.family_defaults.items() if type(c) is not self.config)
        if wrong:
            raise ScnError(f"trainer {self.name!r}: the defaults of {', '.join(wrong)} must be "
                           f"{self.config.__name__}s")


def check_fields(cfg: Any, *, at_least_one: tuple[str, ...] = (), positive: tuple[str, ...] = (),
                 non_negative: tuple[str, ...] = (), unit: tuple[str, ...] = ()) -> None:
    """Range checks for a config's ``__post_init__``; the message names the field."""
    name = type(cfg).__name__
    for f in at_least_one:
        v = getattr(cfg, f)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ScnError(f"{name}.{f} must be an integer of at least 1, got {v!r}")
    rules = ((positive, lambda v: v > 0, "positive"),
             (non_negative, lambda v: v >= 0, "non-negative"),
             (unit, lambda v: 0 <= v <= 1, "in [0, 1]"))
    for names, ok, what in rules:
        for f in names:
            v = getattr(cfg, f)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or not ok(v):
                raise ScnError(f"{name}.{f} must be finite and {what}, got {v!r}")


# built-in trainers: name -> module that defines TRAINER (imported on first use)
_BUILTIN: dict[str, str] = {"ppo": "scn.trainers.ppo", "es": "scn.trainers.es",
                            "acktr": "scn.trainers.acktr"}
_REGISTRY: dict[str, Trainer] = {}


def register(trainer: Trainer) -> Trainer:
    """Add (or replace) a trainer; returns it."""
    clash = [t.name for t in _REGISTRY.values()
             if t.config is trainer.config and t.name != trainer.name]
    if clash:
        raise ScnError(f"trainer {trainer.name!r}: config {trainer.config.__name__} already "
                       f"belongs to {clash[0]!r}")
    _REGISTRY[trainer.name] = trainer
    return trainer


def unregister(name: str) -> None:
    _REGISTRY.pop(name, None)


def trainers() -> Mapping[str, Trainer]:
    """Every registered trainer, built-ins first."""
    for name, module in _BUILTIN.items():
        if name not in _REGISTRY:
            register(importlib.import_module(module).TRAINER)
    order = [*_BUILTIN, *(n for n in _REGISTRY if n not in _BUILTIN)]
    return {n: _REGISTRY[n] for n in order}


def get_trainer(name: str) -> Trainer:
    known = trainers()
    if name not in known:
        raise ScnError(f"unknown algo {name!r}: accepted: {', '.join(known)}")
    return known[name]


def base_config(trainer: Trainer | str, env_id: str, fallback: Any = None) -> Any:
    """The config a run of ``trainer`` on ``env_id`` starts from, before any flag: the trainer's
    defaults for the env's family where it has some (``Trainer.family_defaults``: PPO on an
    Atari game trains with Baselines' Atari settings), else ``fallback`` (an experiment set's
    own settings, written for the envs of the set), else the class defaults.

    The one place that decides it: ``scn train``, sweep cells, experiment sets, ``--dry-run`` and
    the ``scn train`` command lines of a sweep's executors all start here, so that every entry
    point trains one cell with one config (and a rerun finds its runs' ``config.json`` as it
    expects them). A family's defaults win over a set's, because a set's settings (PPO's
    MuJoCo protocol) say nothing about a game; explicit overrides apply on top of either.
    """
    from scn.envs.make import family_name

    trainer = get_trainer(trainer) if isinstance(trainer, str) else trainer
    family = family_name(env_id)
    own = None if family is None else trainer.family_defaults.get(family)
    if own is not None:
        return own
    return trainer.config() if fallback is None else fallback


def trainer_of(cfg: Any) -> Trainer:
    """The trainer whose config class ``cfg`` is an instance of."""
    for t in trainers().values():
        if type(cfg) is t.config:
            return t
    raise ScnError(f"{type(cfg).__name__} is not the config of a registered trainer")


def config_record(cfg: Any) -> dict[str, Any]:
    """A trainer config's fields as ``config.json`` records them. A config class whose fields
    may defer to another (PPO's ``anneal_lr`` etc. to its ``protocol``) defines ``resolved()``,
    which writes those out, so that the record says what ran."""
    resolved = getattr(cfg, "resolved", None)
    return asdict(resolved() if callable(resolved) else cfg)


def config_doc(trainer: Trainer, run: RunSpec, cfg: Any) -> dict[str, Any]:
    """What ``config.json`` holds (before the version keys the run directory adds)."""
    return {"algo": trainer.name, **asdict(run), trainer.name: config_record(cfg)}


# -- the lifecycle -----------------------------------------------------------------------------
def train(run: RunSpec, cfg: Any, out: str | Path, resume: bool = False,
          progress: Progress | None = None, snapshot: Snapshot | None = None) -> Summary:
    """Train the run with the trainer that ``cfg`` configures, into the run directory ``out``.

    A new directory is created (an existing one is refused unless ``resume``); ``resume``
    continues from its last checkpoint, and a finished run returns its summary untouched
    (``_finished``: once its policy file is checked).
    """
    trainer = trainer_of(cfg)
    if run.backend not in trainer.backends:
        raise ScnError(f"{trainer.name} supports the backends {', '.join(trainer.backends)}, "
                       f"not {run.backend!r}")
    learner = trainer.make_learner(run, cfg)  # validates env, spec and backend; writes nothing
    try:
        rundir = RunDir(out, config_doc(trainer, run, cfg), resume=resume)
        try:
            if rundir.finished:
                return _finished(run, learner, rundir)
            checkpoint = rundir.load_checkpoint() if resume else None
            return _run(trainer, run, learner, rundir, checkpoint, progress, snapshot)
        finally:
            rundir.close()
    finally:
        learner.close()


def train_first(run: RunSpec, cfg: Any, out: str | Path, iterations: int) -> Summary:
    """The first ``iterations`` iterations of the run, into the new run directory ``out``, as
    ``train`` would run them: the same learner with the same budget (PPO anneals its learning
    rate over the whole budget), stopped early, then checkpointed (``final.ckpt``) and summarised.
    ``scn verify`` replays a recorded run's beginning with it."""
    trainer = trainer_of(cfg)
    if run.backend not in trainer.backends:
        raise ScnError(f"{trainer.name} supports the backends {', '.join(trainer.backends)}, "
                       f"not {run.backend!r}")
    learner = _FirstIterations(trainer.make_learner(run, cfg), iterations)
    try:
        rundir = RunDir(out, config_doc(trainer, run, cfg))
        try:
            return _run(trainer, run, learner, rundir, None, None)
        finally:
            rundir.close()
    finally:
        learner.close()


class _FirstIterations:
    """A learner that is done after ``iterations`` iterations (or when it says so itself)."""

    def __init__(self, learner: Learner, iterations: int):
        self._learner, self._iterations = learner, iterations

    def done(self, iteration: int, timesteps: int) -> bool:
        return iteration >= self._iterations or self._learner.done(iteration, timesteps)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._learner, name)


def train_seeds(runs: list[RunSpec], cfg: Any, outs: list[str | Path],
                resume: bool | list[bool] = False,
                progress: Progress | None = None,
                snapshot: Snapshot | None = None) -> list[Summary]:
    """Train several seeds of one cell, each into its own run directory (``outs[i]``), as one
    program per iteration where the trainer has a ``MultiLearner`` and the backend is ``jax``.

    Each run directory gets what ``train(runs[i], cfg, outs[i], resume[i])`` would write (logs,
    checkpoints on the same schedule, policy, summary; the wall time is the group's). The runs
    must differ in their seed alone. Seeds go one after another instead (``train``, same
    results) when the trainer or backend has no multi-seed path, and when resumed runs are not
    all at the same iteration (a group killed between two seeds' checkpoints, or a finished seed).
    ``progress`` is called per iteration with the first active seed's numbers. A non-finite
    metric in one seed stops the group (every seed keeps its last checkpoint).
    """
    flags = [resume] * len(runs) if isinstance(resume, bool) else list(resume)
    if not runs or len(outs) != len(runs) or len(flags) != len(runs):
        raise ScnError("train_seeds needs as many run directories and resume flags as runs")
    seeds = [r.seed for r in runs]
    if len(set(seeds)) != len(seeds) or any(
            dataclasses.replace(r, seed=runs[0].seed) != runs[0] for r in runs):
        raise ScnError(f"train_seeds trains seeds of one cell: the runs must differ in their "
                       f"(distinct) seeds alone, got {runs}")
    trainer = trainer_of(cfg)
    if len(runs) == 1 or trainer.make_multi_learner is None or runs[0].backend != "jax":
        return [train(r, cfg, o, f, progress, snapshot)
                for r, o, f in zip(runs, outs, flags, strict=True)]
    if runs[0].backend not in trainer.backends:
        raise ScnError(f"{trainer.name} supports the backends {', '.join(trainer.backends)}, "
                       f"not {runs[0].backend!r}")
    learner = trainer.make_multi_learner(runs, cfg)  # validates everything; writes nothing
    rundirs: list[RunDir] = []
    try:
        for run, out, flag in zip(runs, outs, flags, strict=True):
            rundirs.append(RunDir(out, config_doc(trainer, run, cfg), resume=flag))
        checkpoints = [rd.load_checkpoint() if flag and not rd.finished else None
                       for rd, flag in zip(rundirs, flags, strict=True)]
        at = {_checkpoint_iteration(c) for c in checkpoints}
        run_one_by_one = any(rd.finished for rd in rundirs) or len(at) > 1
        if not run_one_by_one:
            return _run_seeds(trainer, runs, learner, rundirs, checkpoints, progress, snapshot)
    finally:
        for rd in rundirs:
            rd.close()
        learner.close()
    # resumed runs at different iterations: each on its own (a finished one returns its summary)
    return [train(r, cfg, o, f, progress, snapshot)
            for r, o, f in zip(runs, outs, flags, strict=True)]


def _finished(run: RunSpec, learner: Learner, rundir: RunDir) -> Summary:
    """A finished run's summary, once its policy file is checked: a missing or corrupt one is
    written again from the checkpoint of the run's end (``save_policy`` of the state it was
    written from: the same bytes), and refused when no such checkpoint is left."""
    try:
        summary = Summary.from_json(read_summary(rundir.path))
    except ScnError as e:
        raise ScnError(f"{rundir.path}: {e}") from e
    path = rundir.path / POLICY
    problem = _policy_problem(path)
    if problem is None:
        return summary
    end = rundir.end_checkpoint(summary.timesteps)
    if end is None:
        raise ScnError(f"{rundir.path} has finished, but {problem} and no intact checkpoint of "
                       "the run's end is left to write it again from; train the run again into "
                       "another directory")
    learner.load_state_dict(end[1]["state"])
    learner.save_policy(path, {"env_id": run.env_id, "timesteps": summary.timesteps})
    print(f"scn: warning: {problem}; written again from {end[0].name} (the run's end)",
          file=sys.stderr)
    return summary


def _policy_problem(path: Path) -> str | None:
    """What is wrong with a finished run's policy file (missing, corrupt), or None."""
    from scn.policies import read_policy_file

    if not path.is_file():
        return f"{path} is missing"
    try:
        read_policy_file(path)
    except ScnError as e:
        cause = e.__cause__ or e
        return f"{path} is corrupt ({type(cause).__name__}: {cause})"
    return None


def _checkpoint_iteration(checkpoint: dict | None) -> int:
    if checkpoint is None:
        return 0
    state = checkpoint["state"]
    return int(state["iteration"] if "iteration" in state else state["generation"])


def _run_seeds(trainer: Trainer, runs: list[RunSpec], learner: MultiLearner,
               rundirs: list[RunDir], checkpoints: list[dict | None],
               progress: Progress | None, snapshot: Snapshot | None = None) -> list[Summary]:
    """``_run`` for a group of seeds in lock step (all at the same iteration)."""
    if checkpoints[0] is None:
        learner.start()
    else:
        learner.load_state_dicts([c["state"] for c in checkpoints])
    tracks = [_Track(trainer, run, rd, c)
              for run, rd, c in zip(runs, rundirs, checkpoints, strict=True)]

    def active() -> list[bool]:
        return [not learner.done(i, t.iteration, t.timesteps) for i, t in enumerate(tracks)]

    live = active()
    while any(live):
        it_start = time.perf_counter()
        its = learner.iterate(tracks[live.index(True)].iteration, live)
        seconds = time.perf_counter() - it_start
        first = None
        for i, (track, it) in enumerate(zip(tracks, its, strict=True)):
            if it is None:
                continue
            sps = it.steps / seconds
            recent_mean = track.record(it, sps)
            done = learner.done(i, track.iteration, track.timesteps)
            if track.iteration % track.run.checkpoint_every == 0 or done:
                track.save(learner.state_dict(i), final=done)
            if snapshot is not None:
                _aside(tracks, lambda i=i, t=track, d=done: snapshot(
                    t.rundir.path, t.iteration, d, lambda p, m: learner.save_policy(i, p, m)))
            if first is None:
                first = ProgressInfo(track.timesteps, learner.total_timesteps, sps, recent_mean)
        if progress is not None and first is not None:
            progress(first)
        live = active()
    summaries = []
    for i, track in enumerate(tracks):
        if not track.ran:  # resumed from the last checkpoints of a group killed before summaries
            track.save(learner.state_dict(i), final=True)
        summaries.append(track.finish(lambda path, meta, i=i: learner.save_policy(i, path, meta),
                                      learner.summary_extra(i, track.iteration)))
    return summaries


def _aside(tracks: list[_Track], work: Callable[[], None]) -> None:
    """Run ``work`` (a snapshot) outside the wall time of ``tracks``' runs."""
    start = time.perf_counter()
    work()
    for track in tracks:
        track.start += time.perf_counter() - start


class _Track:
    """One run's side of the lifecycle: its counters, logs, checkpoints and summary."""

    def __init__(self, trainer: Trainer, run: RunSpec, rundir: RunDir, checkpoint: dict | None):
        self.trainer, self.run, self.rundir = trainer, run, rundir
        self.iteration, self.timesteps, self.wall_before = 0, 0, 0.0
        if checkpoint is not None:
            state = checkpoint["state"]
            # "generation": ES checkpoints written before the trainer contract
            self.iteration = int(state["iteration"] if "iteration" in state
                                 else state["generation"])
            self.timesteps, self.wall_before = int(checkpoint["timesteps"]), float(state["wall"])
        rundir.open_logs(checkpoint)
        self.saved_at = self.iteration if checkpoint is not None else None
        self.start, self.wall, self.ran = time.perf_counter(), self.wall_before, False

    def record(self, it: Iteration, sps: float) -> float | None:
        """Log one iteration (stop at a non-finite metric); the mean of the last 10 returns."""
        self.ran = True
        bad = [k for k, v in it.metrics.items() if not math.isfinite(float(v))]
        if bad:
            raise _non_finite(self.trainer, self.rundir, self.iteration + 1, bad, self.saved_at)
        base = self.timesteps
        self.timesteps, self.iteration = self.timesteps + it.steps, self.iteration + 1
        rundir = self.rundir
        rundir.log_episodes([(base + at, ret, n) for at, ret, n in it.episodes])
        self.wall = self.wall_before + time.perf_counter() - self.start
        recent = rundir.episode_returns[-10:]
        recent_mean = float(np.mean(recent)) if recent else None
        row = {self.trainer.counter: self.iteration, "timesteps": self.timesteps,
               "episodes": len(rundir.episode_returns),
               "ep_return_mean": "" if recent_mean is None else recent_mean,
               **it.metrics, "sps": sps, "wall_s": self.wall}
        rundir.log_progress(row, {**it.scalars, "charts/SPS": sps}, self.timesteps)
        return recent_mean

    def save(self, state: dict[str, Any], final: bool) -> None:
        self.rundir.save_checkpoint({**state, "iteration": self.iteration, "wall": self.wall},
                                    self.timesteps, final)
        self.saved_at = self.iteration

    def finish(self, save_policy: Callable[[Path, dict], None],
               extra: dict[str, Any]) -> Summary:
        run = self.run
        save_policy(self.rundir.path / POLICY, {"env_id": run.env_id, "timesteps": self.timesteps})
        summary = self.rundir.write_summary({
            "algo": self.trainer.name, "env_id": run.env_id, "policy": run.policy,
            "seed": run.seed, "timesteps": self.timesteps, **extra, "wall_time_s": self.wall,
            "steps_per_second": self.timesteps / self.wall if self.wall > 0 else math.nan})
        return Summary.from_json(summary)


def _run(trainer: Trainer, run: RunSpec, learner: Learner, rundir: RunDir,
         checkpoint: dict | None, progress: Progress | None,
         snapshot: Snapshot | None = None) -> Summary:
    if checkpoint is None:
        learner.start()
    else:
        learner.load_state_dict(checkpoint["state"])
    track = _Track(trainer, run, rundir, checkpoint)
    while not learner.done(track.iteration, track.timesteps):
        it_start = time.perf_counter()
        it = learner.iterate(track.iteration)
        sps = it.steps / (time.perf_counter() - it_start)
        recent_mean = track.record(it, sps)
        done = learner.done(track.iteration, track.timesteps)
        if track.iteration % run.checkpoint_every == 0 or done:
            track.save(learner.state_dict(), final=done)
        if snapshot is not None:
            _aside([track], lambda d=done: snapshot(rundir.path, track.iteration, d,
                                                    learner.save_policy))
        if progress is not None:
            progress(ProgressInfo(track.timesteps, learner.total_timesteps, sps, recent_mean))
    if not track.ran:  # resumed from the last checkpoint of a run killed before its summary
        track.save(learner.state_dict(), final=True)
    return track.finish(learner.save_policy, learner.summary_extra(track.iteration))


def _non_finite(trainer: Trainer, rundir: RunDir, iteration: int, bad: list[str],
                saved_at: int | None) -> ScnError:
    kept = (f"{rundir.path} keeps its last good checkpoint (iteration {saved_at})"
            if saved_at is not None else f"no checkpoint of {rundir.path} was written yet")
    return ScnError(f"{trainer.name}: {', '.join(bad)} became NaN/inf at iteration {iteration}; "
                    f"stopped without saving that iteration ({kept}). The usual causes are a "
                    "setting out of range (a learning rate too large, a coefficient of the wrong "
                    "sign) or an env that returns NaN; the same settings fail the same way, so "
                    "train the corrected settings into a new run directory")
