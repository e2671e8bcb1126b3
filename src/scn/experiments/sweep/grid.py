"""The grid of a sweep: ``Cell`` (one training run), ``Evaluation`` (one test-time evaluation of
trained runs) and ``Sweep`` (a named set of both), with their manifest JSON.

A cell names its trainer by registry name (``scn.trainers``), so every trainer decision (its
config class, its policy family, the backends it runs on, the ``config.json`` it writes) is the
trainer entry's, and a trainer registered in this process is a sweep algo like the built-ins.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Literal

from scn.errors import ScnError
from scn.rundir import run_path
from scn.trainers.base import (
    RunSpec,
    Trainer,
    base_config,
    config_doc,
    get_trainer,
    trainers,
)

Algo = str
Module = Literal["full", "linear", "nonlinear"]
Noise = Literal["none", "action", "obs"]
MANIFEST_FORMAT = "scn-sweep"


def algos() -> tuple[str, ...]:
    """The algos a cell may name: every registered trainer, built-ins first.

    A function rather than a constant, because the registry can grow after import.
    """
    return tuple(trainers())


def with_overrides(base: Any, overrides: Mapping[str, Any]) -> Any:
    """``base`` with some fields replaced; an unknown field name is a ScnError."""
    names = {f.name for f in fields(base)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ScnError(f"{type(base).__name__} has no field(s) {', '.join(unknown)}: accepted: "
                       f"{', '.join(sorted(names))}")
    return replace(base, **overrides)


def field_defaults(cfg: Any) -> dict[str, Any]:
    """Each field of a config class and its default."""
    return {f.name: f.default if f.default is not MISSING else f.default_factory()  # type: ignore[misc]
            for f in fields(cfg)}


def non_default_fields(cfg: Any, base: Any = None) -> dict[str, Any]:
    """The fields of a config that differ from ``base`` (default: its class defaults), as set
    (a field left to another, PPO's ``anneal_lr`` to its ``protocol``, stays None)."""
    against = field_defaults(cfg) if base is None else \
        {f.name: getattr(base, f.name) for f in fields(base)}
    return {name: getattr(cfg, name) for name, value in against.items()
            if getattr(cfg, name) != value}


@dataclass(frozen=True)
class Cell:
    """One training run of a sweep.

    ``algo`` is a registered trainer's name. ``config`` is that trainer's config dataclass, or a
    mapping of field overrides on the config a run on ``env_id`` starts from, or None for that
    config (``scn.trainers.base.base_config``: the class defaults, or the env family's, PPO's
    Atari settings on an Atari game); it is always stored as the config dataclass (which
    validated itself when built). ``backend`` must be one of the trainer's backends. Budget,
    seed and ``checkpoint_every`` are validated by ``RunSpec``.
    """

    algo: Algo
    env_id: str
    policy: str
    seed: int
    total_timesteps: int
    config: Any = None
    checkpoint_every: int = 10
    backend: Literal["gymnasium", "envpool", "jax"] = "gymnasium"

    def __post_init__(self):
        from scn.policies import parse_spec

        trainer = self.trainer  # an unknown algo: a ScnError naming the registered ones
        cfg = self.config
        if cfg is None:
            cfg = base_config(trainer, self.env_id)
        elif isinstance(cfg, Mapping):
            cfg = with_overrides(base_config(trainer, self.env_id), cfg)
        elif type(cfg) is not trainer.config:
            raise ScnError(f"a {self.algo} cell takes a {trainer.config.__name__}, got "
                           f"{type(cfg).__name__}")
        object.__setattr__(self, "config", cfg)
        if self.backend not in trainer.backends:
            raise ScnError(f"{self.algo} supports the backends {', '.join(trainer.backends)}, "
                           f"not {self.backend!r}")
        # budget, seed, checkpoint_every; an env id with keyword arguments in its one spelling
        object.__setattr__(self, "env_id", self.run_spec().env_id)
        spec = parse_spec(self.policy, trainer.policy_family)
        if trainer.policy_family == "es" and spec.cnn:
            raise ScnError(f"{self.policy} is not available for {self.algo.upper()}: its "
                           f"{trainer.policy_family!r} policies have no CNN forward")

    @property
    def trainer(self) -> Trainer:
        return get_trainer(self.algo)

    @property
    def run_dir(self) -> str:
        """The run directory, relative to the runs directory."""
        return run_path(self.env_id, self.algo, self.policy, self.seed)

    def run_spec(self) -> RunSpec:
        return RunSpec(self.env_id, self.policy, self.seed, self.total_timesteps, self.backend,
                       self.checkpoint_every)

    def expected_config(self) -> dict[str, Any]:
        """The ``config.json`` the trainer writes for this cell (less version and commit)."""
        doc = config_doc(self.trainer, self.run_spec(), self.config)
        return json.loads(json.dumps(doc))  # tuples -> lists, as read back from disk

    def default_config(self) -> dict[str, Any]:
        """``expected_config`` with every trainer setting at its default (``config_diff``)."""
        doc = config_doc(self.trainer, self.run_spec(), type(self.config)())
        return json.loads(json.dumps(doc))

    def train_args(self, out: str | Path, resume: bool) -> list[str]:
        """``scn train`` arguments that train this cell into ``out``.

        Only the config fields that differ from the config ``scn train`` starts from on this env
        (``base_config``: the class defaults, or the env family's) become ``--ALGO.FIELD``
        flags, so that ``scn train`` rebuilds exactly this cell's config, the command line
        stays readable in a log, and a default changed later in the code is not pinned by old
        commands.
        """
        args = ["train", "--env", self.env_id, "--algo", self.algo, "--policy", self.policy,
                "--seed", str(self.seed), "--total-timesteps", str(self.total_timesteps),
                "--out", str(out), "--backend", self.backend,
                "--checkpoint-every", str(self.checkpoint_every), "--no-progress"]
        if resume:
            args.append("--resume")
        defaults = field_defaults(self.config)
        for name, value in non_default_fields(self.config,
                                              base_config(self.trainer, self.env_id)).items():
            flag = f"--{self.algo}.{name.replace('_', '-')}"
            if isinstance(value, bool) and isinstance(defaults[name], bool):  # a flag pair
                args.append(flag if value else f"--{self.algo}.no-{name.replace('_', '-')}")
            else:
                args += [flag, repr(value) if isinstance(value, float) else str(value)]
        return args

    def seeds_train_args(self, seeds: list[int], out_template: str, resume: bool) -> list[str]:
        """``scn train --seeds ...`` arguments that train ``seeds`` of this cell (which differ
        from it in their seed alone) together, each into ``out_template`` with ``{seed}``."""
        args = self.train_args(out_template, resume)
        at = args.index("--seed")
        return [*args[:at], "--seeds", *map(str, seeds), *args[at + 2:]]

    def seedless(self) -> Cell:
        """This cell with seed 0: equal for cells that differ in their seed alone."""
        return replace(self, seed=0)

    def to_json(self) -> dict[str, Any]:
        return {"algo": self.algo, "env_id": self.env_id, "policy": self.policy,
                "seed": self.seed, "total_timesteps": self.total_timesteps,
                "checkpoint_every": self.checkpoint_every, "backend": self.backend,
                "config": asdict(self.config), "path": self.run_dir}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Cell:
        """A manifest cell; one written before cells had a backend trains on gymnasium."""
        try:
            return cls(d["algo"], d["env_id"], d["policy"], int(d["seed"]),
                       int(d["total_timesteps"]), dict(d.get("config") or {}),
                       int(d.get("checkpoint_every", 10)), d.get("backend", "gymnasium"))
        except (KeyError, TypeError, ValueError) as e:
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
            if lin.policy != "linear" or not re.match(r"mlp[0-9]*-", mlp.policy):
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
        """The run's policy spec, or ``pseudo-scn-W`` for linear + ``mlp-W`` (``pseudo-scn1-16``
        for linear + ``mlp1-16``)."""
        if self.kind == "run":
            return self.sources[0].policy
        return "pseudo-" + self.sources[1].policy.replace("mlp", "scn", 1)

    @property
    def output(self) -> str:
        """The JSON file, relative to the runs directory."""
        return (f"evals/{run_path(self.env_id, self.algo, self.label, self.seed)}/"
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
            raise ScnError(f"malformed evaluation in a sweep manifest ({e})") from e


@dataclass(frozen=True)
class Sweep:
    """A named grid of cells and the evaluations that read them."""

    name: str
    cells: tuple[Cell, ...]
    evaluations: tuple[Evaluation, ...] = ()
    description: str = ""

    def __post_init__(self):
        if not self.name.strip() or "/" in self.name:
            raise ScnError(f"a sweep needs a name without '/', got {self.name!r}")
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
