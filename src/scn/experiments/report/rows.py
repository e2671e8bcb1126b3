"""The report's tables as typed rows, one frozen dataclass per table, and their CSV form.

The row builders (``tables``, ``aggregates``) make them; the figures, the markdown and the CSV
files read them. A CSV's columns are its row type's fields, in order.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class TrainingRow:
    """Section 1: one (env, algo, policy), over its finished seeds."""

    env_id: str
    algo: str
    policy: str
    seeds: int  # finished
    expected: int | None  # seeds the manifest asks for (None without a manifest)
    incomplete: int
    failed: int
    missing: int
    seed_ids: str  # the finished seeds, space-separated
    timesteps_min: int | None
    timesteps_max: int | None
    total_timesteps: str  # the configured budget(s), e.g. "150000" or "100000-150000"
    final_mean: float
    final_std: float
    average_mean: float
    average_std: float
    params: int | None
    size_vs_mlp64_percent: float | None
    curve_mean: float = math.nan  # the curve average (``metrics.curve_average``)
    curve_std: float = math.nan

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.env_id, self.algo, self.policy)

    @property
    def complete(self) -> bool:
        """Whether it averages as many seeds as the manifest expects."""
        return self.expected is None or self.seeds >= self.expected


@dataclass(frozen=True)
class SettingsRow:
    """Section 1's settings: one (env, algo, policy) and one set of settings among its finished
    runs (a cell whose runs differ has a row per set, ``mixed``)."""

    env_id: str
    algo: str
    policy: str
    seeds: str  # the finished seeds with these settings, space-separated
    settings: str  # "KEY=VALUE, ..." that differ from the trainer's defaults; "" for none
    mixed: bool  # the cell's other runs were trained with other settings
    commits: str  # "COMMIT (runs), ...": the code that trained them


@dataclass(frozen=True)
class ScnVsMlpRow:
    """Section 2: one SCN against one MLP in an (env, algo)."""

    env_id: str
    algo: str
    comparison: str  # "best", "scn-16 vs mlp-64" or both
    scn_policy: str
    mlp_policy: str
    seeds: int  # the seeds both sides ran, each side's mean over them
    seed_ids: str  # those seeds, space-separated
    final_scn: float
    final_mlp: float
    final_improvement_percent: float
    average_scn: float
    average_mlp: float
    average_improvement_percent: float
    complete: bool
    # per metric: SCN - MLP's bootstrap 95% interval and exact permutation p over the seeds
    final_diff_low: float = math.nan
    final_diff_high: float = math.nan
    final_p: float = math.nan
    average_diff_low: float = math.nan
    average_diff_high: float = math.nan
    average_p: float = math.nan
    curve_scn: float = math.nan  # the curve average (``metrics.curve_average``)
    curve_mlp: float = math.nan
    curve_improvement_percent: float = math.nan
    curve_diff_low: float = math.nan
    curve_diff_high: float = math.nan
    curve_p: float = math.nan


@dataclass(frozen=True)
class CurveRow:
    """Section 3: one bin of one (env, policy)'s learning curve of one algo."""

    env_id: str
    policy: str
    timesteps: float  # the bin's right edge
    mean_return: float
    std_return: float
    seeds: int


@dataclass(frozen=True)
class RobustnessRow:
    """Section 4: one (env, algo, policy) under one noise kind and std (0: noise-free)."""

    env_id: str
    algo: str
    policy: str
    noise: str
    noise_std: float
    seeds: int
    mean_return: float
    std_return: float
    degradation_percent: float


@dataclass(frozen=True)
class AblationRow:
    """Section 5: one member (scn, linear or ablation-mlp) of an SCN's ablation group."""

    env_id: str
    algo: str
    group: str  # the scn-W label
    role: str
    policy: str
    seeds: int
    final_mean: float
    final_std: float
    average_mean: float
    average_std: float


@dataclass(frozen=True)
class StructureRow:
    """Section 6: one learned-structure test, subject's return as a percentage of reference's."""

    env_id: str
    algo: str
    test: str  # e.g. "SCN-L / Linear"
    subject: str
    subject_seeds: int
    subject_mean: float
    reference: str
    reference_seeds: int
    reference_mean: float
    percent: float


@dataclass(frozen=True)
class AggregateRow:
    """Section 7: one across-env estimate (IQM or probability of improvement) with its CI."""

    algo: str
    envs: int
    env_ids: str
    reps: int
    bootstrap_seed: int
    normalisation: str
    metric: str  # "IQM" | "P(improvement)"
    policy: str  # a label, "best scn-*", or "X > Y"
    runs_per_env: int | str  # "kx/ky" for P(improvement)
    runs_available: int | str
    estimate: float
    ci_low: float
    ci_high: float
    ci_method: str


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.10g}"
    return str(v)


def write_csv(path: Path, rows: Sequence[Any]) -> None:
    """One CSV of typed rows: a header of the field names, ``""`` for None, ``true``/``false``."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([fld.name for fld in dataclasses.fields(rows[0])])
        for row in rows:
            w.writerow([_cell(v) for v in dataclasses.asdict(row).values()])
