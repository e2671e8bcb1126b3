"""``write_report``: the paper's tables and figures from a runs directory, as markdown, CSV and PNG.

Reads (never writes) ``RUNS_DIR``:

* run directories (any folder with a ``config.json``, read with ``scn.rundir``), usually
  ``<env>/<algo>/<policy>/seed-<n>/``;
* evaluation JSONs under ``evals/`` (one per trained policy x module view x noise level);
* ``sweep.json``, the manifest of the runs and evaluations that were asked for, when present:
  then runs that are missing, unfinished or failed are listed and tables say how many seeds
  of how many expected they average.

Writes to ``out_dir``: ``report.md`` and, for each section whose data exists, its CSV and PNG;
with ``page``, also ``report.html``: the same tables, sortable, and interactive learning curves,
as a static page (``scn.experiments.report.html``).
Metric definitions, the normalisation and the bootstrap are in ``scn.experiments.metrics``.

The package: ``load`` and ``manifest`` read the runs directory, ``tables`` and ``aggregates``
build the typed rows of ``rows``, ``figures`` and ``markdown`` present them; this module puts
the sections together.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from scn.errors import ScnError, require
from scn.experiments import metrics
from scn.experiments.report import atari, environments, figures, html, markdown, settings
from scn.experiments.report.aggregates import aggregate_rows
from scn.experiments.report.load import Eval, Inventory, Run, load_inventory
from scn.experiments.report.params import param_counts
from scn.experiments.report.rows import (
    AblationRow,
    AggregateRow,
    CurveRow,
    RobustnessRow,
    ScnVsMlpRow,
    SettingsRow,
    StructureRow,
    TrainingRow,
    write_csv,
)
from scn.experiments.report.tables import (
    ablation_rows,
    curve_rows,
    learned_structure_rows,
    robustness_rows,
    scn_vs_mlp_rows,
    training_rows,
)

__all__ = [
    "AblationRow", "AggregateRow", "CurveRow", "Eval", "Inventory", "RobustnessRow", "Run",
    "ScnVsMlpRow", "SettingsRow", "StructureRow", "TrainingRow", "ablation_rows", "aggregate_rows",
    "curve_rows", "learned_structure_rows", "load_inventory", "robustness_rows",
    "scn_vs_mlp_rows", "training_rows", "write_report",
]

# output files this package owns; stale ones from an earlier report are removed first
_OUTPUTS = re.compile(r"(report\.md|training\.csv|settings\.csv|reference\.csv|"
                      r"scn_vs_mlp\.csv|"
                      r"curves_[\w.-]+\.(png|csv)|"
                      r"robustness\.(csv|png)|ablation\.(csv|png)|learned_structure\.csv|"
                      r"aggregates\.csv|atari_(table3|games|aggregates|curves)\.csv|"
                      r"atari_curves\.png|report\.html|plotly\.min\.js)")


@dataclass(frozen=True)
class _Data:
    """What the sections are made from (the training rows feed three of them)."""

    inv: Inventory
    training: list[TrainingRow]
    reps: int
    seed: int
    reference: list[TrainingRow]  # the same cells in a results archive (``write_report``)
    reference_dir: Path | None
    settings: list[SettingsRow]  # the cells' settings and code (``report.settings``)
    atari_tolerance: float = atari.DEFAULT_TOLERANCE  # Table 3's "similar" (report.atari)


_Plot = Callable[[list, figures.Colours, Path], None]  # rows, colours, PNG path


@dataclass(frozen=True)
class _Table:
    """One table of a section: ``<name>.csv`` and, drawn by ``plot``, ``<name>.png``."""

    name: str
    rows: list
    plot: _Plot | None = None


@dataclass(frozen=True)
class _Section:
    """One section of report.md, made: its markdown and the tables it writes."""

    text: str
    tables: list[_Table]


_Builder = Callable[[_Data], "_Section | None"]  # None: no data, the section is left out


def _single(name: str, rows: Callable[[_Data], list], text: Callable[[list], str],
            plot: _Plot | None = None) -> _Builder:
    """A section of one table, ``name``: its rows, presented by ``text`` (and ``plot``)."""
    def build(data: _Data) -> _Section | None:
        found = rows(data)
        return _Section(text(found), [_Table(name, found, plot)]) if found else None
    return build


def _curves(data: _Data) -> _Section | None:
    """Learning curves: one table and figure per algo, one section for them all."""
    curves = {algo: rows for algo in sorted({r.algo for r in data.inv.finished()})
              if (rows := curve_rows(data.inv, algo))}
    if not curves:
        return None
    return _Section(markdown.section_curves(list(curves)),
                    [_Table(f"curves_{algo}", rows, partial(figures.plot_curves, algo=algo))
                     for algo, rows in curves.items()])


def _settings(data: _Data) -> _Section | None:
    """The settings that differ from the defaults, the code and the environments of the
    finished runs."""
    if not data.settings:
        return None
    text = markdown.section_settings(data.settings, settings.commit_counts(data.inv.runs))
    return _Section("\n\n".join(filter(None, (text, environments.paragraph(data.inv.runs)))),
                    [_Table("settings", data.settings)])


def _reference(data: _Data) -> _Section | None:
    """The same cells in a results archive (``write_report``'s ``reference``)."""
    if not data.reference:
        return None
    return _Section(markdown.section_reference(data.reference, data.reference_dir),
                    [_Table("reference", data.reference)])


def _atari(data: _Data) -> _Section | None:
    """Table 3, the per-game curve grid and the human-normalised aggregates (Atari runs)."""
    if not atari.has_atari(data.inv):
        return None
    games = atari.game_rows(data.training, data.atari_tolerance)
    table = atari.table3_rows(games)
    aggregates = atari.aggregate_rows(data.inv.finished(), data.reps, data.seed)
    curves = [r for r in curve_rows(data.inv, "ppo") if atari.is_atari(r.env_id)]
    tables = [_Table(name, rows, plot) for name, rows, plot in (
        ("atari_table3", table, None), ("atari_games", games, None),
        ("atari_aggregates", aggregates, None), ("atari_curves", curves, atari.plot_grid))
        if rows]
    return _Section(atari.section(table, games, aggregates, bool(curves)), tables)


# report.md's sections 1 to 7, in order; section 8 (what was left out) is always there
_SECTIONS: tuple[_Builder, ...] = (
    _single("training", lambda d: d.training, markdown.section_training),
    _settings,
    _reference,
    _single("scn_vs_mlp", lambda d: scn_vs_mlp_rows(d.training, d.inv.runs),
            markdown.section_scn_vs_mlp),
    _curves,
    _single("robustness", lambda d: robustness_rows(d.inv), markdown.section_robustness,
            figures.plot_robustness),
    _single("ablation", lambda d: ablation_rows(d.training, d.inv.runs), markdown.section_ablation,
            figures.plot_ablation),
    _single("learned_structure", lambda d: learned_structure_rows(d.inv),
            markdown.section_structure),
    _single("aggregates", lambda d: aggregate_rows(d.inv, d.training, d.reps, d.seed),
            markdown.section_aggregates),
    _atari,
)


def _prepare(runs_dir: Path, out_dir: Path, page: bool = False) -> None:
    """Refuse, before reading anything, what cannot be reported."""
    require("matplotlib", "report", "scn report")
    require("rliable", "report", "scn report")
    if page:
        require("plotly", "report", "scn report --html")
    if not runs_dir.is_dir():
        raise ScnError(f"runs directory {runs_dir} does not exist or is not a directory")
    if out_dir.resolve() == runs_dir.resolve():
        raise ScnError(f"the report needs its own folder, not the runs directory {runs_dir}: "
                       f"e.g. {runs_dir / 'report'}")


def _clear(out_dir: Path) -> None:
    """Create ``out_dir`` and remove its earlier report files (a section may not come back)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.iterdir():
        if old.is_file() and _OUTPUTS.fullmatch(old.name):
            old.unlink()


def _nothing_to_report(inv: Inventory, runs_dir: Path) -> str:
    """Why a runs directory without one run or evaluation gets no report."""
    found = []
    if inv.skipped:
        path, why = inv.skipped[0]
        found.append(f"{len(inv.skipped)} unreadable, e.g. {path}: {why}")
    if inv.missing:
        found.append(f"its sweep.json lists {len(inv.missing)} runs, none started")
    return (f"{runs_dir} holds no run directory (a folder with config.json) and no evaluation"
            + (f" ({'; '.join(found)})" if found else "")
            + ": give the runs directory of a sweep or an experiment set (e.g. runs/scn-vs-mlp)")


def reference_rows(reference: Path | None, runs: list[Run]) -> list[TrainingRow]:
    """The training rows of a results archive for the cells of the finished ``runs``, from its
    runs trained with the same settings (``settings.differences``: a PPO run of one protocol
    is no reference for a run of the other)."""
    if reference is None or not Path(reference).is_dir():
        return []
    cache: dict[str, dict | None] = {}
    wanted = {(r.key, settings.differences(r.config, cache)) for r in runs
              if r.status == "finished"}
    ref = load_inventory(Path(reference))
    ref.runs = [r for r in ref.runs if (r.key, settings.differences(r.config, cache)) in wanted]
    return [r for r in training_rows(ref, {}) if r.seeds > 0]


def pick_reference(candidates: Sequence[Path], runs: list[Run]) -> Path | None:
    """The archive among ``candidates`` with the most reference rows for ``runs`` (the first on
    a tie); None when none has any."""
    best, most = None, 0
    for c in candidates:
        n = len(reference_rows(c, runs))
        if n > most:
            best, most = c, n
    return best


def write_report(runs_dir: Path, out_dir: Path, *, reps: int = metrics.BOOTSTRAP_REPS,
                 seed: int = metrics.BOOTSTRAP_SEED, require_runs: bool = False,
                 reference: Path | Sequence[Path] | None = None,
                 atari_tolerance: float = atari.DEFAULT_TOLERANCE, page: bool = False) -> Path:
    """Write ``out_dir/report.md`` with its CSV tables and PNG figures; returns its path.

    Args:
        runs_dir: the runs directory (read only).
        out_dir: where the report goes (created; may lie inside ``runs_dir``, which is then
            not read as runs). Earlier report files of the same names there are replaced.
        reps: bootstrap replications of the aggregate intervals.
        seed: bootstrap seed.
        require_runs: refuse a runs directory with no run and no evaluation in it (writing
            nothing) instead of reporting zero runs.
        reference: a results archive (``scn archive``): its finished runs of the same cells
            and settings are shown in a section of their own, labelled as such (e.g. the
            paper-budget numbers beside a quick run's); several: the one with the most such
            cells (``pick_reference``).
        atari_tolerance: Table 3's similarity rule: SCN-8 wins a game when it scores at least
            MLP-512 minus this fraction of the game's human - random gap
            (``scn.experiments.report.atari``).
        page: also write ``report.html`` and ``plotly.min.js`` (``report.html``'s module).

    Raises:
        ScnError: ``runs_dir`` is not a directory, ``out_dir`` is ``runs_dir``, matplotlib /
            rliable (plotly, for ``page``) are not installed, or (``require_runs``) there is
            nothing to report.
    """
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    if not (isinstance(atari_tolerance, int | float) and 0 <= atari_tolerance < 1):
        raise ScnError(f"the Atari tolerance is a fraction of a game's human - random gap in "
                       f"[0, 1), got {atari_tolerance!r}")
    _prepare(runs_dir, out_dir, page)
    inv = load_inventory(runs_dir, out_dir)
    if require_runs and not inv.runs and not inv.evals:
        raise ScnError(_nothing_to_report(inv, runs_dir))
    _clear(out_dir)
    keys = {r.key for r in inv.runs} | set(inv.expected or ())
    params = param_counts(inv.runs, keys, runs_dir) if keys else {}
    colours = figures.colours([r.policy for r in inv.runs] + [e.policy for e in inv.evals]
                              + [k[2] for k in keys])
    cells = settings.settings_rows(inv.runs)
    inv.notes.extend(settings.mixed_notes(cells))
    inv.notes.extend(environments.task_notes(inv.runs))
    if reference is not None and not isinstance(reference, str | Path):
        reference = pick_reference([Path(c) for c in reference], inv.runs)
    data = _Data(inv, training_rows(inv, params), reps, seed,
                 reference_rows(reference, inv.runs), reference, cells, atari_tolerance)
    texts, tables = [markdown.header(inv, runs_dir)], {}
    for build in _SECTIONS:
        section = build(data)
        if section is None:
            continue
        for table in section.tables:
            tables[table.name] = table.rows
            write_csv(out_dir / f"{table.name}.csv", table.rows)
            if table.plot is not None:
                table.plot(table.rows, colours, out_dir / f"{table.name}.png")
        texts.append(section.text)
    texts.append(markdown.section_problems(inv))
    path = out_dir / "report.md"
    path.write_text("\n\n".join(texts) + "\n")
    if page:
        title = texts[0].splitlines()[0].removeprefix("# ")
        html.write_site(out_dir, html.site_data(inv, tables, runs_dir, out_dir, colours, title))
    return path
