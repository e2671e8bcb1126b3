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

import importlib
import math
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
    policy: str
    seed: int
    total_timesteps: int
    backend: Backend = "gymnasium"
    """gymnasium or envpool: host vector envs; jax: a JAX-native env stepped inside XLA."""
    checkpoint_every: int = 10
    """Iterations (PPO updates, ES generations) between checkpoints; the last one is always
    checkpointed."""

    def __post_init__(self):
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

    def __post_init__(self):
        if not is_dataclass(self.config):
            raise ScnError(f"trainer {self.name!r}: config must be a dataclass")
        unknown = sorted(set(self.backends) - set(BACKENDS))
        if unknown:
            raise ScnError(f"trainer {self.name!r}: unknown backends {', '.join(unknown)}")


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


def trainer_of(cfg: Any) -> Trainer:
    """The trainer whose config class ``cfg`` is an instance of."""
    for t in trainers().values():
        if type(cfg) is t.config:
            return t
    raise ScnError(f"{type(cfg).__name__} is not the config of a registered trainer")


def config_doc(trainer: Trainer, run: RunSpec, cfg: Any) -> dict[str, Any]:
    """What ``config.json`` holds (before the version keys the run directory adds)."""
    return {"algo": trainer.name, **asdict(run), trainer.name: asdict(cfg)}


# -- the lifecycle -----------------------------------------------------------------------------
def train(run: RunSpec, cfg: Any, out: str | Path, resume: bool = False,
          progress: Progress | None = None) -> Summary:
    """Train the run with the trainer that ``cfg`` configures, into the run directory ``out``.

    A new directory is created (an existing one is refused unless ``resume``); ``resume``
    continues from its last checkpoint, and a finished run returns its summary untouched.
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
                try:
                    return Summary.from_json(read_summary(rundir.path))
                except ScnError as e:
                    raise ScnError(f"{rundir.path}: {e}") from e
            checkpoint = rundir.load_checkpoint() if resume else None
            return _run(trainer, run, learner, rundir, checkpoint, progress)
        finally:
            rundir.close()
    finally:
        learner.close()


def _run(trainer: Trainer, run: RunSpec, learner: Learner, rundir: RunDir,
         checkpoint: dict | None, progress: Progress | None) -> Summary:
    iteration, timesteps, wall_before = 0, 0, 0.0
    if checkpoint is None:
        learner.start()
    else:
        state = checkpoint["state"]
        learner.load_state_dict(state)
        # "generation": ES checkpoints written before the trainer contract
        iteration = int(state["iteration"] if "iteration" in state else state["generation"])
        timesteps, wall_before = int(checkpoint["timesteps"]), float(state["wall"])
    rundir.open_logs(checkpoint)
    saved_at = iteration if checkpoint is not None else None
    start, wall = time.perf_counter(), wall_before

    def save(final: bool) -> None:
        rundir.save_checkpoint({**learner.state_dict(), "iteration": iteration, "wall": wall},
                               timesteps, final)

    ran = False
    while not learner.done(iteration, timesteps):
        ran = True
        it_start = time.perf_counter()
        it = learner.iterate(iteration)
        bad = [k for k, v in it.metrics.items() if not math.isfinite(float(v))]
        if bad:
            raise _non_finite(trainer, rundir, iteration + 1, bad, saved_at)
        base, timesteps, iteration = timesteps, timesteps + it.steps, iteration + 1
        rundir.log_episodes([(base + at, ret, n) for at, ret, n in it.episodes])
        wall = wall_before + time.perf_counter() - start
        sps = it.steps / (time.perf_counter() - it_start)
        recent = rundir.episode_returns[-10:]
        recent_mean = float(np.mean(recent)) if recent else None
        row = {trainer.counter: iteration, "timesteps": timesteps,
               "episodes": len(rundir.episode_returns),
               "ep_return_mean": "" if recent_mean is None else recent_mean,
               **it.metrics, "sps": sps, "wall_s": wall}
        rundir.log_progress(row, {**it.scalars, "charts/SPS": sps}, timesteps)
        done = learner.done(iteration, timesteps)
        if iteration % run.checkpoint_every == 0 or done:
            save(final=done)
            saved_at = iteration
        if progress is not None:
            progress(ProgressInfo(timesteps, learner.total_timesteps, sps, recent_mean))
    if not ran:  # resumed from the last checkpoint of a run killed before its summary
        save(final=True)
    learner.save_policy(rundir.path / POLICY, {"env_id": run.env_id, "timesteps": timesteps})
    summary = rundir.write_summary({
        "algo": trainer.name, "env_id": run.env_id, "policy": run.policy, "seed": run.seed,
        "timesteps": timesteps, **learner.summary_extra(iteration), "wall_time_s": wall,
        "steps_per_second": timesteps / wall if wall > 0 else math.nan})
    return Summary.from_json(summary)


def _non_finite(trainer: Trainer, rundir: RunDir, iteration: int, bad: list[str],
                saved_at: int | None) -> ScnError:
    kept = (f"{rundir.path} keeps its last good checkpoint (iteration {saved_at})"
            if saved_at is not None else f"no checkpoint of {rundir.path} was written yet")
    return ScnError(f"{trainer.name}: {', '.join(bad)} became NaN/inf at iteration {iteration}; "
                    f"stopped without saving that iteration ({kept}). The usual causes are a "
                    "setting out of range (a learning rate too large, a coefficient of the wrong "
                    "sign) or an env that returns NaN; the same settings fail the same way, so "
                    "train the corrected settings into a new run directory")
