"""What the runs were trained with: the settings that differ from their trainer's defaults today,
and the code (``config.json``'s ``git_commit``).

A report pools the seeds of a cell (env, algo, policy); this says which cells ran with other
settings than ``scn train``'s defaults (e.g. ``--ppo.obs-min-var``), and which cells pool runs
trained with different settings, so that neither hides behind an env id.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from typing import Any

from scn.errors import ScnError
from scn.experiments.report.labels import policy_order
from scn.experiments.report.load import Key, Run
from scn.experiments.report.rows import SettingsRow

DEFAULT_BACKEND = "gymnasium"
UNKNOWN_TRAINER = "(no trainer of this name is registered: settings not compared)"


def _defaults(algo: str, cache: dict[str, dict | None]) -> dict | None:
    """The trainer's default config as ``config.json`` writes it (tuples as lists); None for an
    algo no trainer is registered under."""
    if algo not in cache:
        from scn.trainers import get_trainer
        from scn.trainers.base import config_record

        try:
            cache[algo] = json.loads(json.dumps(config_record(get_trainer(algo).config())))
        except ScnError:
            cache[algo] = None
    return cache[algo]


def _value(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def differences(config: dict[str, Any], cache: dict[str, dict | None]) -> tuple[str, ...]:
    """``KEY=VALUE`` for each setting of the run's trainer (and the backend) that is not today's
    default. A setting its config predates counts as its default, the convention by which a new
    setting's default keeps the earlier behaviour (``scn.rundir.config_diff``)."""
    algo = str(config.get("algo"))
    defaults = _defaults(algo, cache)
    if defaults is None:
        return (UNKNOWN_TRAINER,)
    block = config.get(algo)
    block = block if isinstance(block, dict) else {}
    found = [f"{k}={_value(v)}" for k, v in sorted(block.items())
             if k in defaults and v != defaults[k]]
    backend = config.get("backend", DEFAULT_BACKEND)
    if backend != DEFAULT_BACKEND:
        found.insert(0, f"backend={backend}")
    return tuple(found)


def _commit(run: Run) -> str:
    return str(run.config.get("git_commit") or "unknown")[:7]


def _trained(runs: list[Run]) -> list[Run]:
    """The finished run directories (ES's theta views left out: they are their runs)."""
    return [r for r in runs if r.status == "finished" and r.view_of is None]


def _order(key: Key, found: tuple[str, ...]) -> tuple:
    """The training table's order of the cells, then the defaults first."""
    env_id, algo, policy = key
    return (env_id, algo, policy_order(policy), found)


def settings_rows(runs: list[Run]) -> list[SettingsRow]:
    """One row per cell and distinct settings among its finished runs, in the training table's
    order."""
    cache: dict[str, dict | None] = {}
    groups: dict[tuple[Key, tuple[str, ...]], list[Run]] = defaultdict(list)
    for r in _trained(runs):
        groups[(r.key, differences(r.config, cache))].append(r)
    cells = Counter(key for key, _ in groups)
    rows = []
    for (key, found), members in sorted(groups.items(), key=lambda g: _order(*g[0])):
        commits = Counter(_commit(r) for r in members)
        rows.append(SettingsRow(
            *key, seeds=" ".join(str(s) for s in sorted(r.seed for r in members)),
            settings=", ".join(found), mixed=cells[key] > 1,
            commits=", ".join(f"{c} ({n})" for c, n in commits.most_common())))
    return rows


def commit_counts(runs: list[Run]) -> list[tuple[str, int]]:
    """The commits that trained the finished runs, with their numbers of runs, most first."""
    return Counter(_commit(r) for r in _trained(runs)).most_common()


def mixed_notes(rows: list[SettingsRow]) -> list[str]:
    """Section 8's notes: the cells whose means pool runs trained with different settings."""
    by_key: dict[Key, list[SettingsRow]] = defaultdict(list)
    for row in rows:
        if row.mixed:
            by_key[(row.env_id, row.algo, row.policy)].append(row)
    return [f"{env} {algo} {policy} pools runs trained with different settings: "
            + "; ".join(f"seed{'s' if ' ' in r.seeds else ''} {r.seeds}: "
                        f"{r.settings or 'the defaults'}" for r in parts)
            for (env, algo, policy), parts in by_key.items()]
