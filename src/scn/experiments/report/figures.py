"""The report's PNG figures (matplotlib, Agg canvas: no display, no global pyplot state).

Every figure gets its colours from one ``colours`` map, so a policy keeps its colour from one
figure to the next.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from scn.experiments.report.labels import policy_order, task_name
from scn.experiments.report.rows import AblationRow, CurveRow, RobustnessRow

Colours = dict[str, Any]


def colours(labels: Iterable[str]) -> Colours:
    """A tab10 colour per policy label, in table order."""
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {p: cmap(i % 10) for i, p in enumerate(sorted(set(labels), key=policy_order))}


def _figure(n_panels: int, ncols: int, w: float = 4.2, h: float = 3.2):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ncols = max(1, min(ncols, n_panels))
    nrows = math.ceil(n_panels / ncols)
    fig = Figure(figsize=(w * ncols, h * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    return fig, axes


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=100, metadata={"Software": None})  # no matplotlib version in the file


def _band(ax, x: list, mu: list, sd: list, colour: Any, label: str, *fmt: str, **kw: Any) -> None:
    """A mean line (``fmt``, ``kw``: matplotlib's) with its ± 1 std band."""
    x, mu, sd = np.array(x), np.array(mu), np.array(sd)
    ax.plot(x, mu, *fmt, color=colour, label=label, lw=1.5, **kw)
    ax.fill_between(x, mu - sd, mu + sd, color=colour, alpha=0.2, lw=0)


def plot_curves(rows: list[CurveRow], colours: Colours, path: Path, *, algo: str) -> None:
    """Learning curves of one algo: a panel per env, a band per policy."""
    from matplotlib.ticker import EngFormatter

    envs = sorted({r.env_id for r in rows})
    fig, axes = _figure(len(envs), 3)
    for ax, env_id in zip(axes, envs, strict=False):
        mine = [r for r in rows if r.env_id == env_id]
        for policy in sorted({r.policy for r in mine}, key=policy_order):
            pts = [r for r in mine if r.policy == policy]
            _band(ax, [r.timesteps for r in pts], [r.mean_return for r in pts],
                  [r.std_return for r in pts], colours[policy],
                  f"{policy} (n={max(r.seeds for r in pts)})")
        ax.set_title(task_name(env_id), fontsize=10)
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.set_ylabel("episodic return")
        ax.legend(fontsize=7)
    fig.suptitle(f"{algo}: mean over seeds, band ± 1 std", fontsize=11)
    _save(fig, path)


def plot_robustness(rows: list[RobustnessRow], colours: Colours, path: Path) -> None:
    """Test return against noise std: per (env, algo) an action-noise and an obs-noise panel."""
    groups = sorted({(r.env_id, r.algo) for r in rows})
    fig, axes = _figure(2 * len(groups), 2)
    for i, (env_id, algo) in enumerate(groups):
        for j, kind in enumerate(("action", "obs")):
            ax = axes[2 * i + j]
            mine = [r for r in rows if (r.env_id, r.algo, r.noise) == (env_id, algo, kind)]
            for policy in sorted({r.policy for r in mine}, key=policy_order):
                pts = sorted((r for r in mine if r.policy == policy), key=lambda r: r.noise_std)
                _band(ax, [r.noise_std for r in pts], [r.mean_return for r in pts],
                      [r.std_return for r in pts], colours[policy], policy, "o-", ms=3)
            ax.set_title(f"{env_id} ({algo}): {kind} noise", fontsize=10)
            ax.set_xlabel(f"{kind} noise std")
            ax.set_ylabel("mean test return")
            if mine:
                ax.legend(fontsize=7)
    _save(fig, path)


def plot_ablation(rows: list[AblationRow], colours: Colours, path: Path) -> None:
    """Final reward bars of each SCN's ablation group, a panel per (env, algo)."""
    groups = sorted({(r.env_id, r.algo) for r in rows})
    fig, axes = _figure(len(groups), 3)
    for ax, (env_id, algo) in zip(axes, groups, strict=False):
        mine = [r for r in rows if (r.env_id, r.algo) == (env_id, algo)]
        labels = [r.policy if r.role != "ablation-mlp" else f"{r.policy} (abl.)" for r in mine]
        errs = [0.0 if not math.isfinite(r.final_std) else r.final_std for r in mine]
        ax.bar(range(len(mine)), [r.final_mean for r in mine], yerr=errs, capsize=3,
               color=[colours[r.policy] for r in mine])
        ax.set_xticks(range(len(mine)), labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(f"{env_id} ({algo})", fontsize=10)
        ax.set_ylabel("final reward (last 100 episodes)")
    _save(fig, path)
