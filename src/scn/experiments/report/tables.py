"""The row builders of the report's tables, from an ``Inventory`` (and the training table).

Each returns typed rows (``scn.experiments.report.rows``) in the order the tables list them;
an empty list means the section has no data and is left out of the report.
"""

from __future__ import annotations

import math
import re
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence

import numpy as np

from scn.experiments import metrics
from scn.experiments.report.labels import (
    ablation_mlp,
    family,
    policy_order,
    prefix,
    span,
    sweep_size,
)
from scn.experiments.report.load import Eval, Inventory, Key, Run
from scn.experiments.report.rows import (
    AblationRow,
    CurveRow,
    RobustnessRow,
    ScnVsMlpRow,
    StructureRow,
    TrainingRow,
)

# the paper's same-size pairs, per trunk prefix
BASELINES = {"": ("scn-16", "mlp-64"), "cnn-": ("cnn-scn-8", "cnn-mlp-512")}
CURVE_BINS = 50


def _key_order(key: Key) -> tuple:
    return (key[0], key[1], policy_order(key[2]))


# -- section 1: training ----------------------------------------------------------------------
def _training_row(key: Key, runs: list[Run], expected: int | None, missing: int,
                  params: dict[Key, int | None]) -> TrainingRow:
    env_id, algo, policy = key
    done = [r for r in runs if r.status == "finished"]
    fin = metrics.mean_std([r.final for r in done])
    avg = metrics.mean_std([r.average for r in done])
    curve = metrics.mean_std([r.curve_average for r in done])
    n_params = params.get(key)
    base = params.get((env_id, algo, prefix(policy) + "mlp-64"))
    return TrainingRow(
        env_id, algo, policy, seeds=len(done), expected=expected,
        incomplete=sum(r.status == "incomplete" for r in runs),
        failed=sum(r.status == "failed" for r in runs), missing=missing,
        seed_ids=" ".join(str(r.seed) for r in done),
        timesteps_min=min((r.timesteps for r in done), default=None),
        timesteps_max=max((r.timesteps for r in done), default=None),
        total_timesteps=span([r.total_timesteps for r in runs if r.total_timesteps]),
        final_mean=fin.mean, final_std=fin.std, average_mean=avg.mean, average_std=avg.std,
        params=n_params,
        size_vs_mlp64_percent=100.0 * n_params / base if n_params and base else None,
        curve_mean=curve.mean, curve_std=curve.std)


def training_rows(inv: Inventory, params: dict[Key, int | None]) -> list[TrainingRow]:
    """Section 1: one row per (env, algo, policy) seen in runs or in the manifest."""
    by_key: dict[Key, list[Run]] = defaultdict(list)
    for r in inv.runs:
        by_key[r.key].append(r)
    missing = Counter((m["env_id"], m["algo"], m["policy"]) for m in inv.missing)
    return [_training_row(key, sorted(by_key.get(key, []), key=lambda r: r.seed),
                          None if inv.expected is None else inv.expected.get(key, 0),
                          missing.get(key, 0), params)
            for key in sorted(set(by_key) | set(inv.expected or ()), key=_key_order)]


# -- section 2: SCN vs MLP --------------------------------------------------------------------
def _seeds(runs: list[Run]) -> set[int]:
    return {r.seed for r in runs}


def _mean_on(runs: list[Run], seeds: set[int], value: str) -> float:
    """The mean ``final`` or ``average`` of the runs of ``seeds``."""
    return metrics.mean_std([getattr(r, value) for r in runs if r.seed in seeds]).mean


def _pairs(rows: list[TrainingRow], runs: dict[str, list[Run]], trunk: str,
           same_size: tuple[str, str]) -> list[tuple[str, str, str, set[int]]]:
    """``(comparison, scn, mlp, seeds)``: the best size of each family and, if run, the
    same-size pair, each compared over the seeds both sides share. The best sizes are chosen
    over the seeds every size of the sweep has (sizes run on seeds 1-3 against an MLP-64 run on
    1-5 compare on 1-3); where the sizes share no seed, each on its own seeds."""
    fam = {f: [r.policy for r in rows if prefix(r.policy) == trunk and family(r.policy) == f
               and sweep_size(r.policy)]
           for f in ("scn", "mlp")}
    if not fam["scn"] or not fam["mlp"]:
        return []
    every = set.intersection(*(_seeds(runs[p]) for p in fam["scn"] + fam["mlp"]))
    best = [max(fam[f], key=lambda p: _mean_on(runs[p], every or _seeds(runs[p]), "final"))
            for f in ("scn", "mlp")]
    pairs = [("best", *best, _seeds(runs[best[0]]) & _seeds(runs[best[1]]))]
    if all(label in runs for label in same_size):
        same = (" vs ".join(same_size), *same_size,
                _seeds(runs[same_size[0]]) & _seeds(runs[same_size[1]]))
        if same[1:] == pairs[0][1:]:
            pairs[0] = (f"best, {same[0]}", *same[1:])
        else:
            pairs.append(same)
    return [pair for pair in pairs if pair[3]]


def _statistics(runs: dict[str, list[Run]], scn: str, mlp: str, seeds: set[int]
                ) -> dict[str, float]:
    """Per metric (final, average, curve average), SCN - MLP's bootstrap interval and exact
    permutation p over ``seeds`` (``metrics.difference_interval``, ``permutation_p``), and the
    curve averages themselves."""
    out: dict[str, float] = {}
    for value, name in (("final", "final"), ("average", "average"), ("curve_average", "curve")):
        x, y = ([getattr(r, value) for r in runs[p] if r.seed in seeds] for p in (scn, mlp))
        out[f"{name}_diff_low"], out[f"{name}_diff_high"] = metrics.difference_interval(x, y)
        out[f"{name}_p"] = metrics.permutation_p(x, y)
    cs, cm = (_mean_on(runs[p], seeds, "curve_average") for p in (scn, mlp))
    return {**out, "curve_scn": cs, "curve_mlp": cm,
            "curve_improvement_percent": metrics.improvement_percent(cs, cm)}


def _vs_row(env_id: str, algo: str, comparison: str, scn: str, mlp: str, seeds: set[int],
            runs: dict[str, list[Run]], complete: bool) -> ScnVsMlpRow:
    fs, fm, a_s, a_m = (_mean_on(runs[p], seeds, value) for value in ("final", "average")
                        for p in (scn, mlp))
    return ScnVsMlpRow(
        env_id, algo, comparison, scn_policy=scn, mlp_policy=mlp, seeds=len(seeds),
        seed_ids=" ".join(map(str, sorted(seeds))), final_scn=fs, final_mlp=fm,
        final_improvement_percent=metrics.improvement_percent(fs, fm),
        average_scn=a_s, average_mlp=a_m,
        average_improvement_percent=metrics.improvement_percent(a_s, a_m), complete=complete,
        **_statistics(runs, scn, mlp, seeds))


def _finished_by_key(runs: Iterable[Run]) -> dict[Key, list[Run]]:
    """The finished runs with a finite final reward, per (env, algo, policy)."""
    by_key: dict[Key, list[Run]] = defaultdict(list)
    for r in runs:
        if r.status == "finished" and math.isfinite(r.final):
            by_key[r.key].append(r)
    return dict(by_key)


def scn_vs_mlp_rows(training: list[TrainingRow], runs: Iterable[Run]) -> list[ScnVsMlpRow]:
    """Section 2 (Table 1 style): best scn-* vs best mlp-* per (env, algo) by mean final reward,
    and the paper's same-size pair (scn-16 vs mlp-64, cnn-scn-8 vs cnn-mlp-512), from the
    finished ``runs`` of the cells in ``training``; ``complete`` when no cell of the pair has
    fewer finished seeds than its manifest expects."""
    by_key = _finished_by_key(runs)
    groups: dict[tuple[str, str], list[TrainingRow]] = defaultdict(list)
    for row in training:
        if by_key.get(row.key):
            groups[(row.env_id, row.algo)].append(row)
    out = []
    for (env_id, algo), rows in sorted(groups.items()):
        cell = {r.policy: by_key[r.key] for r in rows}
        complete = {r.policy: r.complete for r in rows}
        out += [_vs_row(env_id, algo, comparison, s, m, seeds, cell, complete[s] and complete[m])
                for trunk, same_size in BASELINES.items()
                for comparison, s, m, seeds in _pairs(rows, cell, trunk, same_size)]
    return out


# -- section 3: learning curves ---------------------------------------------------------------
def curve_rows(inv: Inventory, algo: str, bins: int = CURVE_BINS) -> list[CurveRow]:
    """Section 3: per env and policy, the across-seed mean and std of the binned learning curve
    of the finished runs (x = bin's right edge in env steps)."""
    runs = [r for r in inv.finished() if r.algo == algo and r.steps.size]
    out = []
    for env_id in sorted({r.env_id for r in runs}):
        env_runs = [r for r in runs if r.env_id == env_id]
        top = max(max(r.total_timesteps or 0, float(r.steps.max())) for r in env_runs)
        edges = metrics.timestep_grid(top, bins)
        for policy in sorted({r.policy for r in env_runs}, key=policy_order):
            curves = np.stack([metrics.learning_curve(r.steps, r.returns, edges)
                               for r in env_runs if r.policy == policy])
            mean, std, n = metrics.curve_band(curves)
            out += [CurveRow(env_id, policy, x, mu, sd, int(k))
                    for x, mu, sd, k in zip(edges[1:], mean, std, n, strict=True)]
    return out


# -- section 4: robustness --------------------------------------------------------------------
def _noise_levels(evals: list[Eval], kind: str, clean: dict[int, float]
                  ) -> dict[float, dict[int, float]]:
    """Per-seed mean returns per std of one noise kind, std 0 the noise-free ones."""
    levels: dict[float, dict[int, float]] = defaultdict(dict)
    if clean:
        levels[0.0].update(clean)
    for e in evals:
        if e.noise == kind:
            levels[e.noise_std][e.seed] = e.mean_return
    return levels


def robustness_rows(inv: Inventory) -> list[RobustnessRow]:
    """Section 4: mean test return across seeds per noise kind and std, for the full policy of
    every (env, algo, policy) that has noisy evaluations; std 0 is its noise-free evaluation."""
    full = [e for e in inv.evals if e.module == "full"]
    out = []
    for key in sorted({(e.env_id, e.algo, e.policy) for e in full if e.noise != "none"},
                      key=_key_order):
        mine = [e for e in full if (e.env_id, e.algo, e.policy) == key]
        clean = {e.seed: e.mean_return for e in mine if e.noise == "none"}
        clean_mean = metrics.mean_std(list(clean.values())).mean
        for kind in ("action", "obs"):
            levels = _noise_levels(mine, kind, clean)
            if not any(std > 0 for std in levels):
                continue
            for std in sorted(levels):
                ms = metrics.mean_std(list(levels[std].values()))
                out.append(RobustnessRow(*key, kind, std, ms.n, ms.mean, ms.std,
                                         metrics.degradation_percent(ms.mean, clean_mean)))
    return out


# -- section 5: ablation ----------------------------------------------------------------------
def ablation_rows(training: list[TrainingRow], runs: Iterable[Run]) -> list[AblationRow]:
    """Section 5: per (env, algo) and scn-W, final reward of scn-W, linear and the ablation MLP
    mlp-W (an MLP with the label's width: the size of SCN's nonlinear module), each averaged
    over the seeds the group's members all ran (an SCN-16 of seeds 1-5 beside parts of seeds
    1-3 shows seeds 1-3; with no seed in common, each its own). Where some scn-W of an (env,
    algo) has both parts, an scn-W with one only (a size-sweep run beside the ablation's Linear)
    is left out."""
    by = {r.key: r for r in training if r.seeds > 0}
    finished = _finished_by_key(runs)
    groups: dict[tuple[str, str], list[list]] = {}
    for (env_id, algo, policy), row in sorted(by.items()):
        if family(policy) != "scn":
            continue
        labels = [p for (e, a, p) in by if (e, a) == (env_id, algo)]
        members = [("scn", row), ("linear", by.get((env_id, algo, prefix(policy) + "linear"))),
                   ("ablation-mlp", by.get((env_id, algo, ablation_mlp(policy, algo, labels))))]
        if any(r is not None for _, r in members[1:]):
            groups.setdefault((env_id, algo), []).append(members)
    out = []
    for (env_id, algo), scns in groups.items():
        complete = [m for m in scns if all(r is not None for _, r in m)]
        for m in complete or scns:
            present = [(role, r.policy, finished.get(r.key, [])) for role, r in m if r is not None]
            shared = set.intersection(*(_seeds(rs) for _, _, rs in present))
            for role, policy, rs in present:
                mine = [x for x in rs if not shared or x.seed in shared]
                fin = metrics.mean_std([x.final for x in mine])
                avg = metrics.mean_std([x.average for x in mine])
                out.append(AblationRow(env_id, algo, m[0][1].policy, role, policy, fin.n,
                                       fin.mean, fin.std, avg.mean, avg.std))
    return out


# -- section 6: learned structure -------------------------------------------------------------
def _pseudo_target(label: str, scn_labels: Sequence[str]) -> str | None:
    """The SCN a pseudo-SCN label stands for: its name after ``pseudo-``, else by width."""
    rest = label[len("pseudo-"):]
    if rest in scn_labels:
        return rest
    widths = re.findall(r"\d+", rest)
    if widths:
        guess = ("cnn-" if "cnn" in rest else "") + f"scn-{widths[-1]}"
        if guess in scn_labels:
            return guess
    return scn_labels[0] if len(scn_labels) == 1 else None


def _structure_tests(labels: Iterable[str],
                     algo: str) -> list[tuple[str, tuple[str, str], tuple[str, str]]]:
    """``(test, (subject, module), (reference, module))`` for the evaluated labels."""
    labels = list(labels)
    scns = sorted((p for p in labels if family(p) == "scn"), key=policy_order)
    tests = []
    for s in scns:
        tests.append(("SCN-L / Linear", (s, "linear"), (prefix(s) + "linear", "full")))
        tests.append(("SCN-N / ablation MLP", (s, "nonlinear"),
                      (ablation_mlp(s, algo, labels), "full")))
    for p in sorted(x for x in labels if x.startswith("pseudo-")):
        target = _pseudo_target(p, scns) or "scn-?"
        tests.append(("pseudo-SCN / SCN", (p, "full"), (target, "full")))
    return tests


def learned_structure_rows(inv: Inventory) -> list[StructureRow]:
    """Section 6 (noise-free evaluations): SCN-L as % of the Linear policy, SCN-N as % of the
    ablation MLP, pseudo-SCN (trained Linear + trained MLP, summed) as % of SCN; per-seed means
    are averaged first, over the seeds both sides have where they share any (an archive may hold
    more seeds of SCN's full policy than of the tests), then ``percent_of(subject,
    reference)``."""
    clean = [e for e in inv.evals if e.noise == "none"]
    pick: dict[tuple, dict[int, float]] = defaultdict(dict)
    for e in clean:
        pick[(e.env_id, e.algo, e.policy, e.module)][e.seed] = e.mean_return
    out = []
    for env_id, algo in sorted({(e.env_id, e.algo) for e in clean}):
        labels = {e.policy for e in clean if (e.env_id, e.algo) == (env_id, algo)}
        for test, (subj, smod), (ref, rmod) in _structure_tests(labels, algo):
            sv = pick.get((env_id, algo, subj, smod))
            if not sv:
                continue
            rv = pick.get((env_id, algo, ref, rmod), {})
            common = sv.keys() & rv.keys()
            if common:
                sv, rv = ({k: v for k, v in d.items() if k in common} for d in (sv, rv))
            s_ms = metrics.mean_std(list(sv.values()))
            r_ms = metrics.mean_std(list(rv.values()))
            out.append(StructureRow(
                env_id, algo, test, subj if smod == "full" else f"{subj} [{smod}]", s_ms.n,
                s_ms.mean, ref, r_ms.n, r_ms.mean, metrics.percent_of(s_ms.mean, r_ms.mean)))
    return out
