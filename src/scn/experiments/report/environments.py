"""Where the finished runs were trained: ``config.json``'s ``environment`` (``scn.provenance``).

The same settings and seed give other numbers under another MuJoCo or on another CPU, so a
report whose runs come from several environments says so: section 1 lists the environments
with their numbers of runs, and section 8 has a note for each task whose runs were trained in
more than one (its means pool them). A run without the record (made before scn kept it)
counts as ``not recorded``, an environment of its own: it may be any.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from typing import Any

from scn import provenance
from scn.experiments.report.load import Run

UNKNOWN = "not recorded"

_Key = tuple  # hashable: (the start record's items, the resumed records' items) or ()


def _frozen(record: Any) -> tuple:
    return tuple(sorted(record.items())) if isinstance(record, dict) else ()


def environment_key(run: Run) -> _Key:
    """The environment a run was trained in, hashable; ``()`` when it has no record."""
    start = run.config.get(provenance.KEY)
    if not isinstance(start, dict):
        return ()
    resumed = run.config.get(provenance.RESUMED) or []
    return (_frozen(start), tuple(_frozen(r) for r in resumed if isinstance(r, dict)))


def _trained(runs: list[Run]) -> list[Run]:
    """The finished run directories (ES's theta views left out: they are their runs)."""
    return [r for r in runs if r.status == "finished" and r.view_of is None]


def _varying(keys: list[_Key]) -> list[str]:
    """The entries whose values differ between the recorded environments ``keys``."""
    records = [dict(k[0]) for k in keys if k]
    names = {name for r in records for name in r}
    ordered = [n for n in provenance.ORDER if n in names] + sorted(names - set(provenance.ORDER))
    return [n for n in ordered if len({r.get(n) for r in records}) > 1]


def _label(key: _Key, entries: list[str]) -> str:
    """An environment by its ``entries`` (those that vary), with its resumptions, if any."""
    if not key:
        return UNKNOWN
    record = dict(key[0])
    text = ", ".join(f"{n} {record.get(n)}" for n in entries) or "the same"
    if key[1]:
        text += f" (resumed in {len(key[1])} other environment{'s' * (len(key[1]) > 1)})"
    return text


def _groups(runs: list[Run]) -> Counter:
    return Counter(environment_key(r) for r in runs)


def paragraph(runs: list[Run]) -> str:
    """Section 1's line on the environments of the finished runs (empty when there are none)."""
    trained = _trained(runs)
    if not trained:
        return ""
    groups = _groups(trained)
    head = "Environment (`config.json`'s `environment`: library versions, CPU, XLA target): "
    if len(groups) == 1:
        (key, n), = groups.items()
        if not key:
            return head + (f"not recorded for any of the {n} runs (trained before scn recorded "
                           "it).")
        return head + f"the same for all {n} runs: {provenance.describe(dict(key[0]))}."
    entries = _varying(list(groups))
    known = [dict(k[0]) for k in groups if k]
    common = {n: v for n, v in known[0].items()
              if n not in entries and all(r.get(n) == v for r in known)} if known else {}
    parts = "; ".join(f"{_label(k, entries)} ({n} run{'s' * (n > 1)})"
                      for k, n in groups.most_common())
    text = head + f"{len(groups)} different: {parts}."
    if common:
        text += f" Common to the recorded ones: {provenance.describe(common)}."
    return text + " Section 8 names the tasks whose runs were trained in more than one."


def task_notes(runs: list[Run]) -> list[str]:
    """Section 8's notes: each task (env id) whose finished runs were trained in more than one
    environment, with the entries that differ."""
    by_task: dict[str, list[Run]] = defaultdict(list)
    for r in _trained(runs):
        by_task[r.env_id].append(r)
    notes = []
    for env_id, members in sorted(by_task.items()):
        groups = _groups(members)
        if len(groups) < 2:
            continue
        entries = _varying(list(groups))
        parts = "; ".join(f"{_label(k, entries)} ({n} run{'s' * (n > 1)})"
                          for k, n in groups.most_common())
        notes.append(f"{env_id} pools runs trained in different environments "
                     f"(`config.json`'s `environment`): {parts}")
    return notes
