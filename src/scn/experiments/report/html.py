"""``report.html`` (``scn report --html``): the report as a static page beside report.md.

One HTML file holds the page, its script and style, and the report's data as JSON; plotly.js
(the ``plotly`` package's offline bundle) is copied beside it as ``plotly.min.js``. Nothing is
fetched at view time, so the page opens from the file system with no server and no network.
It shows:

* learning curves, a chart per task for the chosen algo: each seed's curve (binned as the PNG
  figures are, ``CURVE_BINS`` bins), the mean over seeds with its ± 1 std band, the x axis in
  env steps or wall time (a seed's own wall clock at each bin; the mean at the seeds' mean wall
  time), the y axis linear or log, policies and seeds switched on and off;
* Table 1 (MuJoCo and Roboschool: best SCN against best MLP), Table 2 (the driving scenarios) and
  Table 3 (Atari games won) with section 2's per-task statistics: SCN - MLP's bootstrap 95%
  interval and permutation p for final, average and curve average, and the intervals as a chart;
* every table of report.md (its CSV rows), sortable and filterable, and a table of the runs
  linking each run's config.json and summary.json.

``tests/unit/test_report_html.py`` opens it in headless Chromium.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections import defaultdict
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from scn import rundir
from scn.experiments import metrics
from scn.experiments.report.labels import policy_order, task_name
from scn.experiments.report.load import Inventory, Run

HTML = "report.html"
PLOTLY = "plotly.min.js"
CURVE_BINS = 100
"""Bins of the page's learning curves (report.md's PNGs have 50)."""

TITLES = {
    "training": "1. Training results", "settings": "1. Settings", "reference": "1. Reference",
    "scn_vs_mlp": "2. SCN vs MLP", "robustness": "4. Robustness", "ablation": "5. Ablation",
    "learned_structure": "6. Learned structure", "aggregates": "7. Across tasks",
    "atari_table3": "Atari: Table 3", "atari_games": "Atari: games",
    "atari_aggregates": "Atari: aggregates",
}
"""The report's tables shown on the page, with report.md's section names (curves are charts)."""


def _num(v: Any) -> Any:
    """A JSON value: 4 significant digits for floats, None for NaN / inf, ints and text as is."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, int | np.integer):
        return int(v)
    v = float(v)
    return float(f"{v:.4g}") if math.isfinite(v) else None


def _rows(rows: list) -> dict[str, Any]:
    """Typed rows as ``{"columns": [...], "rows": [[...], ...]}``."""
    columns = [f.name for f in dataclasses.fields(rows[0])]
    return {"columns": columns,
            "rows": [[_num(v) for v in dataclasses.astuple(r)] for r in rows]}


def _walls(run: Run, at: np.ndarray) -> np.ndarray:
    """The run's wall time at env steps ``at`` (NaN past its last logged iteration)."""
    ends, walls = run.iteration_ends, run.iteration_walls
    ok = np.isfinite(walls)
    if not ok.any():
        return np.full(at.shape, np.nan)
    w = np.interp(at, ends[ok], walls[ok])
    return np.where(at <= ends[ok][-1], w, np.nan)


def _cell_curves(runs: list[Run], edges: np.ndarray) -> dict[str, Any]:
    """One (env, algo, policy): each seed's binned curve and wall times, the mean and std."""
    ys = np.stack([metrics.learning_curve(r.steps, r.returns, edges) for r in runs])
    walls = np.stack([_walls(r, edges[1:]) for r in runs])
    mean, std, _ = metrics.curve_band(ys)
    wall_mean, _, _ = metrics.curve_band(walls)  # NaN-aware: a seed counts where it has a time
    return {"mean": [_num(v) for v in mean], "std": [_num(v) for v in std],
            "wall": [_num(v) for v in wall_mean],
            "seeds": [{"seed": r.seed, "y": [_num(v) for v in y], "wall": [_num(v) for v in w]}
                      for r, y, w in zip(runs, ys, walls, strict=True)]}


def curves(inv: Inventory, bins: int = CURVE_BINS) -> dict[str, dict[str, Any]]:
    """``{algo: {env: {"x": bin right edges, "policies": {policy: _cell_curves}}}}`` of the
    finished runs, on the grid the report's curve tables use."""
    runs = [r for r in inv.finished() if r.steps.size]
    by = defaultdict(list)
    for r in runs:
        by[(r.algo, r.env_id)].append(r)
    out: dict[str, dict[str, Any]] = defaultdict(dict)
    for (algo, env_id), cell in sorted(by.items()):
        top = max(max(r.total_timesteps or 0, float(r.steps.max())) for r in cell)
        edges = metrics.timestep_grid(top, bins)
        policies = sorted({r.policy for r in cell}, key=policy_order)
        out[algo][env_id] = {
            "task": task_name(env_id), "x": [_num(v) for v in edges[1:]],
            "policies": {p: _cell_curves(sorted((r for r in cell if r.policy == p),
                                                key=lambda r: r.seed), edges)
                         for p in policies}}
    return dict(out)


def _link(target: Path, out_dir: Path) -> str | None:
    """A relative URL from the page to ``target`` (None when it does not exist)."""
    if not target.is_file():
        return None
    return Path(os.path.relpath(target.resolve(), out_dir.resolve())).as_posix()


def run_rows(inv: Inventory, runs_dir: Path, out_dir: Path) -> dict[str, Any]:
    """The runs table: one row per run directory, with links to its config and summary."""
    columns = ["env_id", "algo", "policy", "seed", "status", "timesteps", "final", "average",
               "curve_average", "wall_s", "config", "summary"]
    rows = []
    for r in sorted(inv.run_dirs(), key=lambda r: (r.env_id, r.algo, policy_order(r.policy),
                                                   r.seed)):
        d = runs_dir / r.rel
        wall = r.iteration_walls[-1] if r.iteration_walls.size else math.nan
        rows.append([r.env_id, r.algo, r.policy, r.seed, r.status, r.timesteps,
                     *(_num(v) for v in (r.final, r.average, r.curve_average, wall)),
                     _link(d / rundir.CONFIG, out_dir), _link(d / rundir.SUMMARY, out_dir)])
    return {"columns": columns, "rows": rows}


def _colour(c: Any) -> str:
    """A matplotlib RGBA tuple (``figures.colours``) as ``#rrggbb``."""
    return "#" + "".join(f"{round(255 * float(v)):02x}" for v in tuple(c)[:3])


def site_data(inv: Inventory, tables: dict[str, list], runs_dir: Path, out_dir: Path,
              colours: dict[str, Any], title: str) -> dict[str, Any]:
    """Everything the page shows, as JSON-ready values."""
    envs = {r.env_id for r in inv.runs} | {row.env_id for rows in tables.values() for row in rows
                                           if hasattr(row, "env_id")}
    return {"title": title, "runs_dir": str(runs_dir),
            "colours": {p: _colour(c) for p, c in colours.items()},
            "tasks": {e: task_name(e) for e in sorted(envs)},
            "curves": curves(inv),
            "tables": {name: {"title": TITLES[name], **_rows(rows)}
                       for name, rows in tables.items() if name in TITLES and rows},
            "runs": run_rows(inv, runs_dir, out_dir)}


def _asset(name: str) -> str:
    return resources.files("scn.experiments.report").joinpath("site", name).read_text()


def write_site(out_dir: Path, data: dict[str, Any]) -> Path:
    """Write ``report.html`` and ``plotly.min.js`` into ``out_dir``; returns the page's path."""
    from plotly.offline import get_plotlyjs

    # "<" escaped: no "</script>" or "<!--" inside the data can end its script element
    blob = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    title = data["title"].replace("&", "&amp;").replace("<", "&lt;")
    page = (_asset("report.html").replace("/*STYLE*/", _asset("report.css"))
            .replace("/*SCRIPT*/", _asset("report.js")).replace("{{TITLE}}", title)
            .replace("{{DATA}}", blob))
    (out_dir / PLOTLY).write_text(get_plotlyjs(), encoding="utf-8")
    path = out_dir / HTML
    path.write_text(page, encoding="utf-8")
    return path
