"""The Atari section: the paper's Table 3, a per-game learning-curve grid, human-normalised
aggregates.

Table 3 counts the games won by SCN-8 against MLP-512 (PPO, mean over seeds) on final and on
average episodic reward. The paper: "If the metric is similar, we consider SCN wins since it is
smaller", without saying what similar is. Here it is explicit: SCN-8 wins a game when its score
is at least MLP-512's minus ``tolerance`` times the game's score scale, the human - random gap
of its published reference scores (``scn.experiments.atari_scores``; for the five games without
them, the larger of the two absolute scores). The default, ``DEFAULT_TOLERANCE`` = 0.05, is 5% of
the human - random gap (0.05 human-normalised): the paper gives no threshold; 5% of the distance
from random play to a human tester is, we assume, within the seed-to-seed spread of a three-seed
PPO mean on most games (not measured here at 10M steps), and small enough that a clear loss is
not counted as a win. The table also counts the games decided by the rule
(``by rule``), so the strict count (tolerance 0) can be read off; ``scn report
--atari-tolerance`` changes it.

Aggregates: IQM and mean of the human-normalised final rewards over the games that have
reference scores (every run of each game, games equally weighted), with stratified-bootstrap
95% intervals, and the probability that SCN-8 improves on MLP-512 (rliable, Agarwal et al.
2021).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scn.envs.atari import game_of
from scn.envs.ids import base_env_id
from scn.envs.make import family_name
from scn.experiments import metrics
from scn.experiments.atari_scores import REFERENCE, human_normalised
from scn.experiments.report.load import Inventory, Run
from scn.experiments.report.rows import CurveRow, TrainingRow

SCN, MLP = "cnn-scn-8", "cnn-mlp-512"
DEFAULT_TOLERANCE = 0.05
# the paper's Table 3 (games won of 60)
PAPER_TABLE3 = {"final": (35, 25), "average": (34, 26)}


def game_name(env_id: str) -> str:
    """``SpaceInvadersNoFrameskip-v4`` -> ``space_invaders``; a variant keeps its keyword
    arguments (``breakout@repeat_action_probability=0.25``), so that it has a row of its own."""
    base = base_env_id(env_id)
    return game_of(base) + env_id[len(base):]


def is_atari(env_id: str) -> bool:
    """The Atari family's answer (``scn.envs.family_name``), variants included."""
    return family_name(env_id) == "atari"


@dataclass(frozen=True)
class AtariGameRow:
    """One game of Table 3: SCN-8 against MLP-512, means over the finished seeds."""

    game: str
    env_id: str
    scn_seeds: int
    mlp_seeds: int
    scn_final: float
    mlp_final: float
    scn_average: float
    mlp_average: float
    scale: float  # what the tolerance is a fraction of
    scale_from: str  # "human-random" or "max |score|"
    tolerance: float
    final_winner: str  # "scn" or "mlp"
    final_by_rule: bool  # SCN-8 won only because the scores are within the tolerance
    average_winner: str
    average_by_rule: bool


@dataclass(frozen=True)
class AtariTableRow:
    """Table 3: games won on one metric."""

    metric: str  # "final" or "average"
    games: int
    scn_wins: int
    scn_wins_by_rule: int  # of scn_wins: within the tolerance, not strictly better
    mlp_wins: int
    tolerance: float
    paper_scn_wins: int
    paper_mlp_wins: int
    paper_games: int


@dataclass(frozen=True)
class AtariAggregateRow:
    """A human-normalised aggregate of one policy (or a comparison) over the games."""

    metric: str  # "IQM", "mean", "P(scn > mlp)"
    policy: str
    games: int
    runs: int
    estimate: float
    low: float
    high: float
    method: str


def _decide(scn: float, mlp: float, scale: float, tolerance: float) -> tuple[str, bool]:
    """(winner, decided by the similarity rule)."""
    if scn >= mlp:
        return "scn", False
    if mlp - scn <= tolerance * scale:
        return "scn", True
    return "mlp", False


def _scale(env_id: str, a: float, b: float) -> tuple[float, str]:
    game = game_of(env_id)  # a variant: its game's reference scores
    if game in REFERENCE:
        random, human = REFERENCE[game]
        return abs(human - random), "human-random"
    return max(abs(a), abs(b), 1e-9), "max |score|"


def game_rows(training: list[TrainingRow], tolerance: float = DEFAULT_TOLERANCE,
              algo: str = "ppo") -> list[AtariGameRow]:
    """Every Atari game where SCN-8 and MLP-512 both have a finished seed."""
    by = {(t.env_id, t.policy): t for t in training
          if t.algo == algo and t.seeds > 0 and is_atari(t.env_id)}
    rows = []
    for env_id in sorted({e for e, _ in by}):
        s, m = by.get((env_id, SCN)), by.get((env_id, MLP))
        if s is None or m is None:
            continue
        scale, scale_from = _scale(env_id, s.final_mean, m.final_mean)
        fw, fr = _decide(s.final_mean, m.final_mean, scale, tolerance)
        aw, ar = _decide(s.average_mean, m.average_mean,
                         _scale(env_id, s.average_mean, m.average_mean)[0], tolerance)
        rows.append(AtariGameRow(game_name(env_id), env_id, s.seeds, m.seeds, s.final_mean,
                                 m.final_mean, s.average_mean, m.average_mean, scale,
                                 scale_from, tolerance, fw, fr, aw, ar))
    return rows


def table3_rows(games: list[AtariGameRow]) -> list[AtariTableRow]:
    if not games:
        return []
    out = []
    for metric in ("final", "average"):
        winners = [getattr(g, f"{metric}_winner") for g in games]
        by_rule = sum(getattr(g, f"{metric}_by_rule") for g in games)
        paper = PAPER_TABLE3[metric]
        out.append(AtariTableRow(metric, len(games), winners.count("scn"), by_rule,
                                 winners.count("mlp"), games[0].tolerance, *paper, 60))
    return out


def aggregate_rows(runs: list[Run], reps: int, seed: int) -> list[AtariAggregateRow]:
    """IQM and mean human-normalised final reward per policy, P(SCN-8 > MLP-512); over the games
    with reference scores where every listed policy has a finished run."""
    runs = [r for r in runs if is_atari(r.env_id) and game_of(r.env_id) in REFERENCE
            and r.algo == "ppo"]
    policies = sorted({r.policy for r in runs})
    games = sorted(e for e in {r.env_id for r in runs}
                   if all(any(r.env_id == e and r.policy == p for r in runs) for p in policies))
    if not games:
        return []

    def matrix(policy: str) -> tuple[np.ndarray, int]:
        cols = [sorted((r for r in runs if r.env_id == e and r.policy == policy),
                       key=lambda r: r.seed) for e in games]
        k = min(len(c) for c in cols)
        return np.array([[human_normalised(game_of(e), r.final) for r in c[:k]]
                         for e, c in zip(games, cols, strict=True)]).T, sum(map(len, cols))

    mats = {p: matrix(p) for p in policies}
    out = []
    for p in policies:
        mat, n = mats[p]
        for name, func in (("IQM", metrics.iqm), ("mean", _mean)):
            ci = metrics.interval_estimate(mat, func, reps, seed)
            out.append(AtariAggregateRow(name, p, len(games), n, *ci))
    if SCN in mats and MLP in mats:
        ci = metrics.interval_estimate([mats[SCN][0], mats[MLP][0]],
                                       metrics.probability_of_improvement, reps, seed)
        out.append(AtariAggregateRow(f"P({SCN} > {MLP})", f"{SCN} vs {MLP}", len(games),
                                     mats[SCN][1] + mats[MLP][1], *ci))
    return out


def _mean(scores: np.ndarray) -> float:
    return float(np.mean(scores))


def plot_grid(rows: list[CurveRow], colours: dict, path: Path) -> None:
    """The per-game learning curves as a grid of small plots (the paper's appendix)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import EngFormatter

    from scn.experiments.report.labels import policy_order

    envs = sorted({r.env_id for r in rows})
    ncols = min(6, len(envs))
    nrows = -(-len(envs) // ncols)
    fig = Figure(figsize=(max(2.6 * ncols, 5.5), 2.0 * nrows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(envs):]:
        ax.set_visible(False)
    labels = sorted({r.policy for r in rows}, key=policy_order)
    for ax, env_id in zip(axes, envs, strict=False):
        for policy in labels:
            pts = [r for r in rows if r.env_id == env_id and r.policy == policy]
            if not pts:
                continue
            x = np.array([r.timesteps for r in pts])
            mu, sd = np.array([r.mean_return for r in pts]), np.array([r.std_return for r in pts])
            ax.plot(x, mu, color=colours[policy], lw=1.0, label=policy)
            ax.fill_between(x, mu - sd, mu + sd, color=colours[policy], alpha=0.2, lw=0)
        ax.set_title(game_name(env_id), fontsize=8)
        ax.tick_params(labelsize=6)
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncols=len(labels), fontsize=8)
    fig.suptitle("Atari, PPO: whole-game raw score, mean over seeds, band ± 1 std", fontsize=10)
    fig.savefig(path, dpi=80, metadata={"Software": None})


def section(table: list[AtariTableRow], games: list[AtariGameRow],
            aggregates: list[AtariAggregateRow], has_grid: bool) -> str:
    """The report.md text of the Atari section."""
    lines = ["## Atari (paper Table 3)", ""]
    if table:
        tol = table[0].tolerance
        lines += [
            f"Games won by SCN-8 vs MLP-512 (PPO, mean over seeds), of {table[0].games} games "
            f"with both policies finished. SCN-8 wins a game when its score is at least MLP-512's "
            f"minus {tol:g} x the game's human - random score gap (the paper: \"if the metric is "
            "similar, we consider SCN wins since it is smaller\"); *by rule* counts those wins.",
            "", "| metric | SCN-8 | (by rule) | MLP-512 | games | paper SCN / MLP (of 60) |",
            "| --- | --- | --- | --- | --- | --- |"]
        for r in table:
            lines.append(f"| {r.metric} reward | {r.scn_wins} | {r.scn_wins_by_rule} | "
                         f"{r.mlp_wins} | {r.games} | {r.paper_scn_wins} / {r.paper_mlp_wins} |")
        lines += ["", "| game | seeds | SCN-8 final | MLP-512 final | SCN-8 average | "
                  "MLP-512 average | final | average |", "| --- | --- | --- | --- | --- | --- |"
                  " --- | --- |"]
        for g in games:
            def mark(w: str, rule: bool) -> str:
                return "SCN-8 (similar)" if rule else "SCN-8" if w == "scn" else "MLP-512"
            lines.append(f"| {g.game} | {g.scn_seeds} / {g.mlp_seeds} | {g.scn_final:.1f} | "
                         f"{g.mlp_final:.1f} | {g.scn_average:.1f} | {g.mlp_average:.1f} | "
                         f"{mark(g.final_winner, g.final_by_rule)} | "
                         f"{mark(g.average_winner, g.average_by_rule)} |")
        lines += ["", "Data: `atari_table3.csv`, `atari_games.csv`."]
    if aggregates:
        lines += ["", f"Human-normalised final reward over {aggregates[0].games} games with "
                  "published reference scores (`scn.experiments.atari_scores`), "
                  "stratified-bootstrap 95% intervals:", "",
                  "| metric | policy | runs | estimate | 95% interval |",
                  "| --- | --- | --- | --- | --- |"]
        for a in aggregates:
            lines.append(f"| {a.metric} | {a.policy} | {a.runs} | {a.estimate:.3f} | "
                         f"[{a.low:.3f}, {a.high:.3f}] |")
        lines += ["", "Data: `atari_aggregates.csv`."]
    if has_grid:
        lines += ["", "![Atari learning curves](atari_curves.png)", "",
                  "Data: `atari_curves.csv`."]
    return "\n".join(lines) + "\n"


def has_atari(inv: Inventory) -> bool:
    return any(is_atari(r.env_id) for r in inv.finished())
