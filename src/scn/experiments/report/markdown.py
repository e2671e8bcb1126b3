"""The markdown of ``report.md``: one ``section_*`` function per section, from its typed rows.

Each section explains its table in a sentence or two (what is averaged, over what, and which
CSV holds every number), since the report is read without this code at hand.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from scn.experiments import metrics
from scn.experiments.report.labels import policy_order, span, task_name
from scn.experiments.report.load import THETA, Inventory
from scn.experiments.report.rows import (
    AblationRow,
    AggregateRow,
    RobustnessRow,
    ScnVsMlpRow,
    SettingsRow,
    StructureRow,
    TrainingRow,
)
from scn.experiments.report.tables import CURVE_BINS


def _num(v: float | None, digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:,.{digits}f}"


def _pm(mean: float, std: float) -> str:
    if not math.isfinite(mean):
        return "n/a"
    return _num(mean) if not math.isfinite(std) else f"{_num(mean)} ± {_num(std)}"


def _md_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def header(inv: Inventory, runs_dir: Path) -> str:
    """The title and a line on what was found (and what the manifest expected)."""
    title = f"# SCN report: {inv.experiment}" if inv.experiment else "# SCN report"
    finished = [r for r in inv.run_dirs() if r.status == "finished"]
    budget = span([r.timesteps for r in finished])
    return (title + f"\n\nRuns directory: `{runs_dir}`. {len(finished)} finished run(s)"
            + (f", {budget} env steps each" if budget else "")
            + f"; {len(inv.evals)} evaluation(s)."
            + ("" if inv.expected is None else
               f" Manifest: {sum(inv.expected.values())} run(s) expected."))


# -- section 1 ----------------------------------------------------------------------------------
ES_METRICS = (
    "ES is reported twice. **es**: the population's training episodes (perturbed members, with "
    "action noise), the paper-comparable metric: the paper's average episodic reward is the "
    "mean over the learning curve's training episodes, which for ES are the population's, and "
    "es-starter's headline curve (EpRewMean) is the population mean. **es-theta**: the "
    "unperturbed policy, the one that is saved and deployed: its average is the mean of one "
    "noise-free episode per generation, its final reward the 10-episode evaluation at the end "
    "of the run (not counted in the budget). The two can rank policies differently.\n\n")

def _seeds_cell(row: TrainingRow) -> str:
    if row.expected is None:
        return str(row.seeds)
    return f"{row.seeds}/{row.expected}{'' if row.complete else ' *'}"


def section_training(rows: list[TrainingRow]) -> str:
    body = _md_table(
        ["env", "algo", "policy", "seeds", "timesteps run", "final reward", "average reward",
         "curve average", "params", "% of MLP-64"],
        [(r.env_id, r.algo, r.policy, _seeds_cell(r),
          span([v for v in (r.timesteps_min, r.timesteps_max) if v is not None]) or "-",
          _pm(r.final_mean, r.final_std), _pm(r.average_mean, r.average_std),
          _pm(r.curve_mean, r.curve_std), "n/a" if r.params is None else f"{r.params:,}",
          _num(r.size_vs_mlp64_percent)) for r in rows])
    text = ("## 1. Training results\n\nFinished runs only: mean ± sample std over seeds of the "
            "final reward (mean return of the last 100 training episodes), the average "
            "episodic reward (mean over all training episodes) and the curve average (mean "
            "over the run's iterations of the mean return of the last 100 episodes, the curve "
            "Baselines logs: the paper's \"average reward\" is an average over its learning "
            "curve, so Table 1's average column compares with this one; the average episodic "
            "reward weights a run's many short early episodes more). *timesteps run* is the "
            "env-step budget the finished runs actually ran. *params*: policy network parameters "
            "(Gaussian log-std excluded). Table: `training.csv`.\n\n"
            + (ES_METRICS if any(r.algo.endswith(THETA) for r in rows) else "") + body)
    if any(not r.complete for r in rows):
        text += ("\n\n\\* fewer finished seeds than the manifest expects: these means average "
                 "fewer seeds; see *Missing / incomplete / skipped*.")
    return text


def section_settings(rows: list[SettingsRow], commits: list[tuple[str, int]]) -> str:
    """Section 1's settings: the cells trained with other settings than the defaults, the code."""
    shown = [r for r in rows if r.settings or r.mixed]
    alike = len({(r.algo, r.settings) for r in rows}) == 1  # e.g. an experiment set's own
    defaults = "(`scn train --algo ALGO --help`)"
    if not shown:
        text = f"Every finished run was trained with its trainer's default settings {defaults}"
    elif alike:
        text = (f"Every finished run was trained with these settings, which differ from the "
                f"{rows[0].algo} defaults {defaults}: {rows[0].settings}")
    else:
        text = ("The finished runs below were trained with settings that differ from their "
                f"trainer's defaults {defaults}; every other finished run with the defaults")
    text = ("### Settings and code\n\n" + text
            + ". Table: `settings.csv` (every cell, with the commits that trained it).")
    if shown and not alike:
        text += "\n\n" + _md_table(
            ["env", "algo", "policy", "seeds", "settings (not the defaults)"],
            [(r.env_id, r.algo, r.policy, r.seeds + (" †" if r.mixed else ""),
              r.settings or "the defaults") for r in shown])
        if any(r.mixed for r in shown):
            text += ("\n\n† a cell whose runs were trained with different settings: its means "
                     "pool them (see *Missing / incomplete / skipped*).")
    if commits:
        text += ("\n\nCode (`config.json`'s `git_commit`): "
                 + ", ".join(f"{c} ({n} run{'s' if n > 1 else ''})" for c, n in commits) + ".")
    return text


def section_reference(rows: list[TrainingRow], where: Path | None) -> str:
    """The same cells from a results archive, clearly apart from this run's numbers."""
    body = _md_table(
        ["env", "algo", "policy", "seeds", "timesteps run", "final reward", "average reward"],
        [(r.env_id, r.algo, r.policy, f"{r.seeds} ({r.seed_ids})",
          span([v for v in (r.timesteps_min, r.timesteps_max) if v is not None]) or "-",
          _pm(r.final_mean, r.final_std), _pm(r.average_mean, r.average_std)) for r in rows])
    return (f"## 1b. Reference: the same cells in the results archive `{where}`\n\n"
            "**Not this run's numbers**: finished runs of the same env, algo, policy and "
            "settings from the committed results archive (`scn archive`), at the budget and "
            "seeds listed, "
            "for comparison with the runs above (a shorter budget ends lower). Table: "
            "`reference.csv`.\n\n" + body)


# -- section 2 ----------------------------------------------------------------------------------
def _bold_pair(a: float, b: float) -> tuple[str, str]:
    sa, sb = _num(a), _num(b)
    if math.isfinite(a) and math.isfinite(b) and a != b:
        return (f"**{sa}**", sb) if a > b else (sa, f"**{sb}**")
    return sa, sb


def _vs_cells(r: ScnVsMlpRow) -> tuple:
    fs, fm = _bold_pair(r.final_scn, r.final_mlp)
    a_s, a_m = _bold_pair(r.average_scn, r.average_mlp)
    mark = "" if r.complete else " *"
    return (task_name(r.env_id), r.env_id, r.algo, r.comparison,
            f"{r.scn_policy} vs {r.mlp_policy}{mark}", r.seed_ids, fs, fm,
            _num(r.final_improvement_percent), a_s, a_m, _num(r.average_improvement_percent))


def _improvement_summary(rows: list[ScnVsMlpRow]) -> list[str]:
    """Per algo and comparison, the mean improvement over the envs."""
    summary = defaultdict(list)
    for r in rows:
        for part in r.comparison.split(", "):
            summary[(r.algo, part)].append(r)
    lines = []
    for (algo, comparison), rs in sorted(summary.items()):
        f_mean = metrics.mean_std([r.final_improvement_percent for r in rs]).mean
        a_mean = metrics.mean_std([r.average_improvement_percent for r in rs]).mean
        lines.append(f"- {algo}, {comparison}: mean improvement over {len(rs)} env(s): final "
                     f"{_num(f_mean)}%, average {_num(a_mean)}%")
    if any(not r.complete for r in rows):
        lines.append("- \\* averages fewer seeds than the manifest expects")
    return lines


def _ci(low: float, high: float) -> str:
    return f"[{_num(low)}, {_num(high)}]"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "-"
    return f"**{p:.3f}**" if p < 0.05 else f"{p:.3f}"


def _stats_cells(r: ScnVsMlpRow) -> tuple:
    return (r.env_id, r.algo, r.comparison, f"{r.scn_policy} vs {r.mlp_policy}", r.seed_ids,
            _num(r.final_scn - r.final_mlp), _ci(r.final_diff_low, r.final_diff_high),
            _p(r.final_p), _num(r.average_scn - r.average_mlp),
            _ci(r.average_diff_low, r.average_diff_high), _p(r.average_p), _num(r.curve_scn),
            _num(r.curve_mlp), _num(r.curve_improvement_percent),
            _ci(r.curve_diff_low, r.curve_diff_high), _p(r.curve_p))


STATISTICS = (
    "\n\n### Per-task statistics\n\nFor each row above: the difference SCN - MLP of the "
    "seed means, its 95% bootstrap percentile interval (each side's seeds resampled on their "
    "own, 2,000 times, fixed seed) and the exact two-sided permutation p-value (every split "
    "of the pooled seeds into two groups of the same sizes; five seeds a side give at best "
    "p = 0.008; p < 0.05 in bold), for the final reward, the average episodic reward and the "
    "curve average (the paper's average reward), with the curve averages and their % "
    "improvement. A *best* row chose its sizes by the final reward on these seeds, which "
    "the test does not correct for. With five seeds a side a difference can be real and not "
    "reach p < 0.05; p says how often seed noise alone gives a gap this large.\n\n")


def section_scn_vs_mlp(rows: list[ScnVsMlpRow]) -> str:
    text = ("## 2. SCN vs MLP\n\nPer env and algo, the best scn-* and the best mlp-* (by mean "
            "final reward over the sizes scn-W / mlp-W run, not an ablation's mlp1-16) and, "
            "where both were run, the paper's same-size pair. Both sides are averaged over "
            "*seeds*, the seeds both ran; the best sizes are chosen over the seeds every size "
            "ran (a size sweep on seeds 1-3 beside an MLP-64 on seeds 1-5 compares on 1-3). "
            "% improvement = 100 (SCN - MLP) / |MLP|. Table: `scn_vs_mlp.csv`.\n\n")
    text += _md_table(["task", "env", "algo", "comparison", "SCN vs MLP", "seeds", "final SCN",
                       "final MLP", "final %", "average SCN", "average MLP", "average %"],
                      [_vs_cells(r) for r in rows])
    text += "\n\n" + "\n".join(_improvement_summary(rows)) + STATISTICS
    return text + _md_table(["env", "algo", "comparison", "SCN vs MLP", "seeds", "final diff",
                             "95% CI", "p", "average diff", "95% CI", "p", "curve avg SCN",
                             "curve avg MLP", "curve %", "95% CI", "p"],
                            [_stats_cells(r) for r in rows])


# -- sections 3 to 5 ----------------------------------------------------------------------------
def section_curves(algos: list[str]) -> str:
    text = ("## 3. Learning curves\n\nFinished runs. Each seed's training episodes are binned "
            f"by the env step at which they ended ({CURVE_BINS} bins; an empty bin holds the "
            "previous value); line = mean over seeds, band = ± 1 sample std over seeds. "
            + ("For ES the episodes are the population members' episodes, at the env-step "
               "count of their generation; for es-theta, the unperturbed policy's noise-free "
               "episode of each generation. " if "es" in algos else "")
            + "Data: `curves_<algo>.csv`.\n")
    for algo in algos:
        text += f"\n### {algo}\n\n![learning curves, {algo}](curves_{algo}.png)\n"
    return text


def robustness_tally(rows: list[RobustnessRow], baseline: str = "mlp-64") -> str:
    """One line per algo and SCN label: in how many (env, noise, std > 0) cells it degrades less
    than ``baseline`` (the paper's Figure 6 claim, counted)."""
    deg: dict[tuple, dict[str, float]] = defaultdict(dict)  # cell -> policy -> degradation
    for r in rows:
        if r.noise_std > 0:
            deg[(r.algo, r.env_id, r.noise, r.noise_std)][r.policy] = r.degradation_percent
    subjects = sorted({(cell[0], p) for cell, by in deg.items() for p in by
                       if p.startswith("scn-")}, key=lambda ap: (ap[0], policy_order(ap[1])))
    lines = []
    for algo, scn in subjects:
        cells = [by for cell, by in deg.items() if cell[0] == algo and scn in by and baseline in by]
        if cells:
            less = [by for by in cells if by[scn] < by[baseline]]
            lines.append(f"{algo.upper()}: {scn.upper()} degrades less than {baseline.upper()} "
                         f"in {len(less)} of {len(cells)} (env, noise, std > 0) cells.")
    return "\n".join(lines)


def section_robustness(rows: list[RobustnessRow]) -> str:
    top = {(r.env_id, r.algo, r.noise): r.noise_std  # the largest std per panel
           for r in sorted(rows, key=lambda r: r.noise_std)}
    table = [(r.env_id, r.algo, r.noise, _num(r.noise_std, 3), r.policy, r.seeds,
              _pm(r.mean_return, r.std_return), _num(r.degradation_percent))
             for r in rows if r.noise_std == top[(r.env_id, r.algo, r.noise)]]
    tally = robustness_tally(rows)
    return ("## 4. Robustness\n\nMean test return of the full policy (mean of each seed's "
            "evaluation, band ± 1 std over seeds) against the std of Gaussian noise added at "
            "test time to the actions or to the observations; std 0 is the noise-free "
            "evaluation. Degradation = 100 (R(0) - R(std)) / |R(0)|. All levels: "
            "`robustness.csv`.\n\n![robustness](robustness.png)\n\n"
            + (tally + "\n\n" if tally else "") + "At the largest noise level:\n\n"
            + _md_table(["env", "algo", "noise", "std", "policy", "seeds", "return",
                         "degradation %"], table))


def section_ablation(rows: list[AblationRow]) -> str:
    table = [(r.env_id, r.algo, r.group, r.role, r.policy, r.seeds,
              _pm(r.final_mean, r.final_std), _pm(r.average_mean, r.average_std))
             for r in rows]
    return ("## 5. Ablation\n\nFinal reward of SCN, the Linear policy and the ablation MLP "
            "(mlp-W, the width of SCN's nonlinear module), mean ± std over the seeds its "
            "members all ran (an SCN of more seeds than its parts shows those seeds only; "
            "section 1 has all). Table: `ablation.csv`.\n\n![ablation](ablation.png)\n\n" +
            _md_table(["env", "algo", "SCN", "role", "policy", "seeds", "final reward",
                       "average reward"], table))


# -- sections 6 and 7 ---------------------------------------------------------------------------
NEAR_ZERO = 0.05
"""A learned-structure reference below this share of its env's largest evaluated return (ES
HalfCheetah's Linear at 0.1 beside SCN's 654) is left out of the mean percentages."""


def section_structure(rows: list[StructureRow]) -> str:
    table = [(r.env_id, r.algo, r.test, r.subject, r.subject_seeds, _num(r.subject_mean),
              r.reference, r.reference_seeds, _num(r.reference_mean), _num(r.percent))
             for r in rows]
    scale = defaultdict(float)  # the largest return of each (env, algo)'s evaluations
    for r in rows:
        key = (r.env_id, r.algo)
        scale[key] = max(scale[key], abs(r.subject_mean), abs(r.reference_mean))
    summary = defaultdict(list)
    for r in rows:  # a percentage of a negative or near-zero reference has no meaning
        if r.reference_mean > NEAR_ZERO * scale[(r.env_id, r.algo)]:
            summary[(r.algo, r.test)].append(r.percent)
    lines = [f"- {algo}: {test.split(' / ')[0]} achieves {_num(metrics.mean_std(p).mean, 0)}% of "
             f"{test.split(' / ')[1]} (mean over {metrics.mean_std(p).n} env(s) whose reference "
             f"return is above {NEAR_ZERO:.0%} of the env's largest)"
             for (algo, test), p in sorted(summary.items())]
    return ("## 6. Learned structure\n\nNoise-free test returns (mean over each seed's "
            "evaluation, then over seeds). SCN-L / SCN-N: SCN run with its linear / nonlinear "
            "stream alone; pseudo-SCN: a trained Linear policy and a trained MLP summed. "
            "% = 100 subject / |reference| (meaningful for positive returns). Table: "
            "`learned_structure.csv`.\n\n" +
            _md_table(["env", "algo", "test", "subject", "seeds", "return", "reference",
                       "seeds", "return", "%"], table) + "\n\n" + "\n".join(lines))


def _truncation_note(rows: list[AggregateRow]) -> str:
    """Which IQM rows use fewer runs than there were (the matrix needs as many in every env)."""
    truncated = [r for r in rows if r.metric == "IQM" and
                 r.runs_per_env * r.envs < r.runs_available]
    if not truncated:
        return ""
    return ("\n\nRuns per env = the fewest any env has (the lowest seeds); "
            + ", ".join(f"{r.algo} {r.policy}: {r.runs_per_env} of {r.runs_available} runs "
                        f"used over {r.envs} envs" for r in truncated))


def section_aggregates(rows: list[AggregateRow]) -> str:
    table = [(r.algo, r.metric, r.policy, r.envs, r.runs_per_env, _num(r.estimate, 3),
              f"[{_num(r.ci_low, 3)}, {_num(r.ci_high, 3)}]") for r in rows]
    first = rows[0]
    algos_by_norm: dict[str, list[str]] = {}
    for r in rows:
        algos = algos_by_norm.setdefault(r.normalisation, [])
        if r.algo not in algos:
            algos.append(r.algo)
    where = "; ".join(f"{', '.join(algos)}: {norm}" for norm, algos in algos_by_norm.items())
    text = ("## 7. Aggregates across envs\n\nFinal reward of each finished run, normalised per "
            "(env, algo) by min-max over the finished runs (every seed) of SCN-16 and MLP-64 "
            f"where both ran on every env, else of every policy below ({where}). Other "
            "policies are placed on the pair's scale and may fall outside [0, 1], so an "
            "ablation or another size does not rescale the pair's comparison. IQM "
            "(interquartile mean over runs x envs, rliable) and probability "
            "of improvement P(X > Y) (per env over run pairs, ties 1/2, averaged over envs), "
            f"with 95% stratified-bootstrap percentile intervals ({first.reps} "
            f"replications, seed {first.bootstrap_seed}; {first.ci_method}). "
            "*best scn-\\** / *best mlp-\\**: in each env the size scn-W / mlp-W with the best "
            "mean final reward. Table: `aggregates.csv`.\n\n")
    text += _md_table(["algo", "metric", "policy", "envs", "runs / env", "estimate", "95% CI"],
                      table)
    return text + _truncation_note(rows)


# -- section 8 ----------------------------------------------------------------------------------
def _budget(total: int | None) -> str:
    return "?" if total is None else f"{total:,}"


def _runs_parts(inv: Inventory) -> list[str]:
    """Missing, incomplete and failed runs."""
    parts = []
    if inv.missing:
        parts.append("### Missing runs (in the manifest, no run directory)\n\n" + _md_table(
            ["env", "algo", "policy", "seed", "path", "note"],
            [(m["env_id"], m["algo"], m["policy"], m["seed"], f"`{m['path']}`", m["note"])
             for m in sorted(inv.missing, key=lambda m: m["path"])]))
    incomplete = [r for r in inv.run_dirs() if r.status == "incomplete"]
    if incomplete:
        parts.append("### Incomplete runs (no summary.json; excluded from the tables)\n\n" +
                     _md_table(["env", "algo", "policy", "seed", "path", "timesteps reached"],
                               [(r.env_id, r.algo, r.policy, r.seed, f"`{r.rel}`",
                                 f"{r.timesteps:,} / {_budget(r.total_timesteps)}")
                                for r in incomplete]))
    failed = [r for r in inv.run_dirs() if r.status == "failed"]
    if failed:
        parts.append("### Failed runs (excluded from the tables)\n\n" + _md_table(
            ["env", "algo", "policy", "seed", "path", "reason"],
            [(r.env_id, r.algo, r.policy, r.seed, f"`{r.rel}`", r.reason) for r in failed]))
    return parts


def _missing_eval_cells(e: dict) -> tuple:
    return (f"`{e['path']}`", e.get("env_id", ""), e.get("algo", ""),
            e.get("policy", e.get("label", "")), e.get("seed", ""), e.get("module", ""),
            e.get("noise", ""), e.get("noise_std", ""),
            f"failed: {e['error']}" if e.get("error") else "")


def _file_parts(inv: Inventory) -> list[str]:
    """Skipped files, missing evaluations, runs the manifest does not list, notes."""
    parts = []
    if inv.skipped:
        parts.append("### Skipped files and directories\n\n" + _md_table(
            ["path", "reason"], [(f"`{p}`", reason.replace("|", "\\|"))
                                 for p, reason in inv.skipped]))
    if inv.missing_evals:
        parts.append("### Missing evaluations (in the manifest, no file)\n\n" + _md_table(
            ["path", "env", "algo", "policy", "seed", "module", "noise", "std", "note"],
            [_missing_eval_cells(e) for e in inv.missing_evals]))
    if inv.unlisted:
        parts.append("### Runs not in the manifest (included)\n\n" +
                     "\n".join(f"- `{p}`" for p in inv.unlisted))
    if inv.notes:
        parts.append("### Notes\n\n" + "\n".join(f"- {n}" for n in inv.notes))
    return parts


def section_problems(inv: Inventory) -> str:
    """Section 8, always present: what the tables leave out, and why."""
    parts = _runs_parts(inv) + _file_parts(inv)
    if not parts:
        return "## 8. Missing / incomplete / skipped\n\nNothing: every run and file was used."
    return "## 8. Missing / incomplete / skipped\n\n" + "\n\n".join(parts)
