"""Section 7: IQM and probability of improvement across envs, with bootstrap intervals.

Scores: each finished run's final reward, min-max normalised per (env, algo) so that every env
weighs about the same. The bounds are the min and max over the finished runs (every seed) of the
paper's pair, SCN-16 and MLP-64, where both ran on every env: then the runs of other policies (a
Linear ablation, another size) are placed on that scale, may fall outside [0, 1], and cannot
rescale the SCN-16 / MLP-64 comparison. Otherwise the bounds are over every aggregated policy.
rliable needs a ``[runs, envs]`` matrix, so each env contributes its lowest-seeded ``k`` runs,
``k`` the fewest any env has; the rows say ``k`` and how many there were.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from scn.experiments import metrics
from scn.experiments.report.labels import family, policy_order, prefix
from scn.experiments.report.load import Inventory, Run
from scn.experiments.report.rows import AggregateRow, ScnVsMlpRow, TrainingRow
from scn.experiments.report.tables import scn_vs_mlp_rows

Scores = tuple[np.ndarray, int, int]  # normalised [k, envs], k, runs available
PAIR = ("scn-16", "mlp-64")  # the paper's headline comparison, Table 1's default sizes


def _bounds_policies(runs: list[Run], envs: list[str], subjects: list[dict[str, str]]
                     ) -> tuple[dict[str, set[str]], str]:
    """Per env the labels whose runs set its bounds, and the normalisation's description."""
    if all(any(r.policy == p and r.env_id == e for r in runs) for p in PAIR for e in envs):
        return ({e: set(PAIR) for e in envs},
                f"per-env min-max over the runs of {' and '.join(PAIR)}")
    return ({e: {label_of[e] for label_of in subjects} for e in envs},
            "per-env min-max over the aggregated policies' runs")


def _scorer(runs: list[Run], envs: list[str], bounded_by: dict[str, set[str]]
            ) -> Callable[[dict[str, str]], Scores]:
    """Scores of a subject given as the label it has in each env; the bounds of each env are
    those of the runs of the labels ``bounded_by`` names there."""
    finals = {e: [r.final for r in runs if r.env_id == e and r.policy in bounded_by[e]]
              for e in envs}
    bounds = {e: (min(finals[e]), max(finals[e])) for e in envs}

    def scores(label_of: dict[str, str]) -> Scores:
        cols = [sorted((r for r in runs if r.env_id == e and r.policy == label_of[e]),
                       key=lambda r: r.seed) for e in envs]
        k = min(len(c) for c in cols)
        mat = np.array([[r.final for r in c[:k]] for c in cols]).T  # [k, envs]
        norm = np.stack([metrics.minmax_normalise(mat[:, j], *bounds[e])
                         for j, e in enumerate(envs)], axis=1)
        return norm, k, sum(len(c) for c in cols)

    return scores


def _best_labels(vs: list[ScnVsMlpRow], algo: str, envs: list[str]) -> dict[str, dict[str, str]]:
    """``best scn-*`` / ``best mlp-*``: per env the sizes of Table 1's sweep that section 2
    compares as the best (``tables.scn_vs_mlp_rows``), where it has them for every env."""
    best = {r.env_id: r for r in vs if r.algo == algo and r.comparison.startswith("best")
            and prefix(r.scn_policy) == ""}
    if not all(e in best for e in envs):
        return {}
    return {"best scn-*": {e: best[e].scn_policy for e in envs},
            "best mlp-*": {e: best[e].mlp_policy for e in envs}}


def _compared(labels: list[str], subjects: dict) -> list[tuple[str, str]]:
    """The P(improvement) pairs: every scn-* against every mlp-* of its trunk, best vs best."""
    pairs = [(s, m) for s in labels if family(s) == "scn"
             for m in labels if family(m) == "mlp" and prefix(m) == prefix(s)]
    if {"best scn-*", "best mlp-*"} <= subjects.keys():
        pairs.append(("best scn-*", "best mlp-*"))
    return pairs


def _algo_rows(algo: str, runs: list[Run], vs: list[ScnVsMlpRow], reps: int, seed: int
               ) -> list[AggregateRow]:
    """One algo's IQM per label and best-of-family, then its P(improvement) pairs; none when
    fewer than two envs ran both families (an across-env aggregate of one env says nothing)."""
    envs = sorted(e for e in {r.env_id for r in runs}
                  if {family(r.policy) for r in runs if r.env_id == e} >= {"scn", "mlp"})
    if len(envs) < 2:
        return []
    labels = [p for p in sorted({r.policy for r in runs}, key=policy_order)
              if all(any(r.policy == p and r.env_id == e for r in runs) for e in envs)]
    subjects = {p: dict.fromkeys(envs, p) for p in labels} | _best_labels(vs, algo, envs)
    bounded_by, normalisation = _bounds_policies(runs, envs, list(subjects.values()))
    scores = _scorer(runs, envs, bounded_by)
    mats = {name: scores(label_of) for name, label_of in subjects.items()}

    def row(metric: str, policy: str, k: int | str, n: int | str, ci: metrics.Interval):
        return AggregateRow(algo, len(envs), " ".join(envs), reps, seed, normalisation, metric,
                            policy, k, n, ci.estimate, ci.low, ci.high, ci.method)

    out = [row("IQM", name, k, n_all,
               metrics.interval_estimate(mat, metrics.iqm, reps=reps, seed=seed))
           for name, (mat, k, n_all) in mats.items()]
    for s, m in _compared(labels, subjects):
        (xs, kx, nx), (ys, ky, ny) = mats[s], mats[m]
        ci = metrics.interval_estimate([xs, ys], metrics.probability_of_improvement, reps=reps,
                                       seed=seed)
        out.append(row("P(improvement)", f"{s} > {m}", f"{kx}/{ky}", f"{nx}/{ny}", ci))
    return out


def aggregate_rows(inv: Inventory, training: list[TrainingRow], reps: int, seed: int
                   ) -> list[AggregateRow]:
    """Section 7, per algo over the envs that have both a finished scn-* and mlp-*."""
    finished = inv.finished()
    vs = scn_vs_mlp_rows(training, finished)
    return [row for algo in sorted({r.algo for r in finished})
            for row in _algo_rows(algo, [r for r in finished
                                         if r.algo == algo and math.isfinite(r.final)],
                                  vs, reps, seed)]
