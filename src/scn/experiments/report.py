"""``write_report``: the paper's tables and figures from a runs directory, as markdown, CSV and PNG.

Reads (never writes) ``RUNS_DIR``:

* run directories (any folder with a ``config.json``; DESIGN section 3), usually
  ``<env>/<algo>/<policy>/seed-<n>/``;
* evaluation JSONs under ``evals/`` (one per trained policy x module view x noise level);
* ``sweep.json``, the manifest of the runs and evaluations that were asked for, when present:
  then runs that are missing, unfinished or failed are listed and tables say how many seeds
  of how many expected they average.

Writes to ``out_dir``: ``report.md`` and, for each section whose data exists, its CSV and PNG.
Metric definitions, the normalisation and the bootstrap are in ``scn.experiments.metrics``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scn.errors import ScnError, require
from scn.experiments import metrics

MODULES = ("full", "linear", "nonlinear")
NOISES = ("none", "action", "obs")
BASELINES = {"": ("scn-16", "mlp-64"), "cnn-": ("cnn-scn-8", "cnn-mlp-512")}
CURVE_BINS = 50
# output files this module owns; stale ones from an earlier report are removed first
_OUTPUTS = re.compile(r"(report\.md|training\.csv|scn_vs_mlp\.csv|curves_[\w.-]+\.(png|csv)|"
                      r"robustness\.(csv|png)|ablation\.(csv|png)|learned_structure\.csv|"
                      r"aggregates\.csv)")

Key = tuple[str, str, str]  # (env_id, algo, policy)


# == loading ===================================================================================
@dataclass
class Run:
    """One run directory as read from disk."""

    rel: str
    env_id: str
    algo: str
    policy: str
    seed: int
    total_timesteps: int | None
    status: str  # finished | incomplete | failed
    timesteps: int  # env steps reached
    steps: np.ndarray  # [episodes] env step at which each episode ended
    returns: np.ndarray  # [episodes]
    reason: str = ""

    @property
    def key(self) -> Key:
        return (self.env_id, self.algo, self.policy)

    @property
    def final(self) -> float:
        return metrics.final_reward(self.returns)

    @property
    def average(self) -> float:
        return metrics.average_episodic_reward(self.returns)


@dataclass
class Eval:
    rel: str
    env_id: str
    algo: str
    policy: str
    seed: int
    module: str
    noise: str
    noise_std: float
    mean_return: float
    episodes: int | None


@dataclass
class Inventory:
    runs: list[Run] = field(default_factory=list)
    evals: list[Eval] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (path, reason)
    missing: list[dict] = field(default_factory=list)  # manifest cells with no run dir
    missing_evals: list[dict] = field(default_factory=list)
    expected: Counter | None = None  # manifest cells per key
    unlisted: list[str] = field(default_factory=list)  # runs the manifest does not name
    notes: list[str] = field(default_factory=list)
    experiment: str | None = None

    def finished(self) -> list[Run]:
        return [r for r in self.runs if r.status == "finished"]


def _rel(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix()


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text())


def _read_episodes(path: Path, tolerate_torn_tail: bool) -> tuple[np.ndarray, np.ndarray]:
    """``episodes.csv`` -> (steps, returns). A torn last line is dropped for unfinished runs."""
    with open(path, newline="") as f:
        text = f.read()
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or "timesteps" not in header or "return" not in header:
        raise ValueError(f"header {header!r} lacks timesteps,return")
    it, ir = header.index("timesteps"), header.index("return")
    rows = list(reader)
    steps, rets = [], []
    for n, row in enumerate(rows, start=2):
        if not row:
            continue
        try:
            if len(row) != len(header):
                raise ValueError
            s, r = float(row[it]), float(row[ir])
        except ValueError:
            if tolerate_torn_tail and n == len(rows) + 1:
                break
            raise ValueError(f"line {n}: {','.join(row)!r} is not timesteps,return,...") from None
        steps.append(s)
        rets.append(r)
    return np.asarray(steps, float), np.asarray(rets, float)


def _last_progress_timesteps(path: Path) -> int | None:
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        for row in reversed(rows):
            try:
                return int(float(row["timesteps"]))
            except (KeyError, TypeError, ValueError):
                continue
    except OSError:
        return None
    return None


def _load_run(d: Path, root: Path) -> Run:
    """Read one run directory; raises ValueError with the reason it must be skipped."""
    try:
        cfg = _read_json(d / "config.json")
        if not isinstance(cfg, dict):
            raise ValueError("not a JSON object")
        env_id, algo, policy = str(cfg["env_id"]), str(cfg["algo"]), str(cfg["policy"])
        seed = int(cfg["seed"])
        total = cfg.get("total_timesteps")
        total = None if total is None else int(total)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"corrupt config.json ({type(e).__name__}: {e})") from e
    summary = None
    if (d / "summary.json").is_file():
        try:
            summary = _read_json(d / "summary.json")
            if not isinstance(summary, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as e:
            raise ValueError(f"corrupt summary.json ({type(e).__name__}: {e})") from e
    status, reason = "incomplete", ""
    if summary is not None:
        status = "finished" if summary.get("status") == "finished" else "failed"
        if status == "failed":
            reason = str(summary.get("error") or f"summary status {summary.get('status')!r}")
    steps, rets = np.zeros(0), np.zeros(0)
    if (d / "episodes.csv").is_file():
        try:
            steps, rets = _read_episodes(d / "episodes.csv", tolerate_torn_tail=summary is None)
        except (OSError, ValueError, UnicodeDecodeError) as e:
            raise ValueError(f"corrupt episodes.csv ({e})") from e
    elif status == "finished":
        raise ValueError("finished (summary.json) but has no episodes.csv")
    if status == "finished":
        try:
            reached = int(summary["timesteps"])
        except (KeyError, TypeError, ValueError):
            reached = int(steps[-1]) if steps.size else 0
    else:
        progress = _last_progress_timesteps(d / "progress.csv")
        reached = progress if progress is not None else int(steps[-1]) if steps.size else 0
    return Run(_rel(d, root), env_id, algo, policy, seed, total, status, reached, steps, rets,
               reason)


def _load_eval(path: Path, root: Path) -> Eval:
    try:
        doc = _read_json(path)
        if not isinstance(doc, dict):
            raise ValueError("not a JSON object")
        module, noise = str(doc.get("module", "full")), str(doc.get("noise", "none"))
        if module not in MODULES or noise not in NOISES:
            raise ValueError(f"module {module!r} / noise {noise!r} unknown")
        std = 0.0 if noise == "none" else float(doc["noise_std"])
        mean = float(doc["mean_return"])
        ev = Eval(_rel(path, root), str(doc["env_id"]), str(doc["algo"]), str(doc["policy"]),
                  int(doc["seed"]), module, noise, std, mean,
                  None if doc.get("episodes") is None else int(doc["episodes"]))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"not an evaluation JSON ({type(e).__name__}: {e})") from e
    if not math.isfinite(std) or std < 0 or not math.isfinite(mean):
        raise ValueError(f"not an evaluation JSON (noise_std {std}, mean_return {mean})")
    return ev


def _walk(root: Path, prune: Sequence[Path]) -> Iterable[tuple[Path, list[str]]]:
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        d = Path(dirpath)
        dirnames[:] = sorted(n for n in dirnames if (d / n).resolve() not in prune)
        yield d, filenames
        if "config.json" in filenames:
            dirnames[:] = []  # a run directory: nothing below it is another run


def load_inventory(runs_dir: Path, out_dir: Path | None = None) -> Inventory:
    """Everything ``write_report`` needs from ``runs_dir``, plus what it could not use and why."""
    root = Path(runs_dir)
    inv = Inventory()
    evals_dir = root / "evals"
    prune = [p.resolve() for p in (evals_dir, out_dir) if p is not None]
    for d, files in _walk(root, prune):
        if "config.json" not in files:
            continue
        try:
            inv.runs.append(_load_run(d, root))
        except ValueError as e:
            inv.skipped.append((_rel(d, root), str(e)))
    seen: dict[tuple, str] = {}
    if evals_dir.is_dir():
        for d, files in _walk(evals_dir, prune[1:]):
            for name in sorted(files):
                if not name.endswith(".json"):
                    continue
                try:
                    ev = _load_eval(d / name, root)
                except ValueError as e:
                    inv.skipped.append((_rel(d / name, root), str(e)))
                    continue
                k = (ev.env_id, ev.algo, ev.policy, ev.seed, ev.module, ev.noise, ev.noise_std)
                if k in seen:
                    inv.skipped.append((ev.rel, f"duplicate of {seen[k]}"))
                    continue
                seen[k] = ev.rel
                inv.evals.append(ev)
    _apply_manifest(inv, root)
    return inv


def _apply_manifest(inv: Inventory, root: Path) -> None:
    path = root / "sweep.json"
    if not path.is_file():
        return
    try:
        doc = _read_json(path)
        cells, evaluations = list(doc.get("cells", [])), list(doc.get("evaluations", []))
        for c in cells:
            str(c["path"]), str(c["env_id"]), str(c["algo"]), str(c["policy"]), int(c["seed"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        inv.skipped.append(("sweep.json", f"corrupt manifest, ignored ({type(e).__name__}: {e})"))
        return
    inv.experiment = doc.get("experiment")
    inv.expected = Counter((str(c["env_id"]), str(c["algo"]), str(c["policy"])) for c in cells)
    runs = {r.rel: r for r in inv.runs}
    skipped = {p for p, _ in inv.skipped}
    listed = set()
    for c in cells:
        rel = Path(c["path"]).as_posix().strip("/")
        listed.add(rel)
        run = runs.get(rel)
        if run is None:
            if rel in skipped:
                continue  # listed under skipped with its reason
            note = "directory exists without config.json" if (root / rel).is_dir() else ""
            if c.get("error") or c.get("status") == "failed":
                note = f"failed: {c.get('error') or 'status failed'}"
            inv.missing.append({**c, "path": rel, "note": note})
            continue
        if (run.env_id, run.algo, run.policy, run.seed) != (
                str(c["env_id"]), str(c["algo"]), str(c["policy"]), int(c["seed"])):
            inv.notes.append(f"{rel}: its config.json ({run.env_id}, {run.algo}, {run.policy}, "
                             f"seed {run.seed}) differs from the manifest cell; its config is "
                             "used")
        if run.status == "incomplete" and (c.get("error") or c.get("status") == "failed"):
            run.status, run.reason = "failed", str(c.get("error") or "status failed")
    inv.unlisted = sorted(r.rel for r in inv.runs if r.rel not in listed)
    for e in evaluations:
        try:
            rel = Path(e["path"]).as_posix().strip("/")
        except (KeyError, TypeError):
            inv.notes.append(f"manifest evaluation without a path: {e!r}")
            continue
        if not (root / rel).is_file():
            inv.missing_evals.append({**e, "path": rel})


# == parameter counts ==========================================================================
def _param_counts(runs: list[Run], keys: Iterable[Key], root: Path) -> dict[Key, int | None]:
    """Network parameter counts (Gaussian log-std excluded): from a run's policy.scn, else
    built from the env's spaces (another run's policy.scn, else the simulator); None if neither."""
    from scn.policies import ActionSpace, count_params, make_policy, read_policy_file

    docs: dict[Key, Any] = {}
    spaces: dict[str, tuple] = {}
    for r in sorted(runs, key=lambda r: r.status != "finished"):
        f = root / r.rel / "policy.scn"
        if r.key in docs or not f.is_file():
            continue
        try:
            policy, _, _, doc = read_policy_file(f)
        except ScnError:
            continue
        docs[r.key] = count_params(policy).network
        spaces.setdefault(r.env_id, (tuple(doc["obs_shape"]), ActionSpace.from_dict(doc["action"])))
    out: dict[Key, int | None] = {}
    for key in keys:
        env_id, algo, policy = key
        if key in docs:
            out[key] = docs[key]
            continue
        if env_id not in spaces:
            try:
                from scn.envs import env_spaces

                spaces[env_id] = env_spaces(env_id)
            except Exception:  # unknown id or simulator not installed: no count, not an error
                spaces[env_id] = None
        try:
            sp = spaces[env_id]
            out[key] = None if sp is None else count_params(make_policy(policy, algo, *sp)).network
        except Exception:  # a label that is not a spec (e.g. pseudo-...)
            out[key] = None
    return out


# == tables ====================================================================================
def _prefix(label: str) -> str:
    return "cnn-" if label.startswith("cnn-") else ""


def _family(label: str) -> str:
    """``scn``, ``mlp``, ``linear``, ``loco`` ... of a policy label (ignoring a ``cnn-`` trunk)."""
    return label[len(_prefix(label)):].split("-")[0]


def _policy_order(label: str) -> tuple:
    fam = _family(label)
    rank = {"scn": 0, "mlp": 1, "linear": 2, "loco": 3, "pseudo": 5}.get(fam, 4)
    widths = tuple(-int(w) for w in re.findall(r"\d+", label))
    return (rank, _prefix(label), widths, label)


def _span(values: Sequence[int]) -> str:
    v = sorted(set(values))
    if not v:
        return ""
    return str(v[0]) if len(v) == 1 else f"{v[0]}-{v[-1]}"


def training_rows(inv: Inventory, params: dict[Key, int | None]) -> list[dict]:
    """Section 1: one row per (env, algo, policy) seen in runs or in the manifest."""
    by_key: dict[Key, list[Run]] = defaultdict(list)
    for r in inv.runs:
        by_key[r.key].append(r)
    keys = set(by_key) | set(inv.expected or ())
    missing = Counter((m["env_id"], m["algo"], m["policy"]) for m in inv.missing)
    rows = []
    for key in sorted(keys, key=lambda k: (k[0], k[1], _policy_order(k[2]))):
        env_id, algo, policy = key
        runs = sorted(by_key.get(key, []), key=lambda r: r.seed)
        done = [r for r in runs if r.status == "finished"]
        fin = metrics.mean_std([r.final for r in done])
        avg = metrics.mean_std([r.average for r in done])
        n_params = params.get(key)
        base = params.get((env_id, algo, _prefix(policy) + "mlp-64"))
        rows.append({
            "env_id": env_id, "algo": algo, "policy": policy,
            "seeds": len(done),
            "expected": None if inv.expected is None else inv.expected.get(key, 0),
            "incomplete": sum(r.status == "incomplete" for r in runs),
            "failed": sum(r.status == "failed" for r in runs),
            "missing": missing.get(key, 0),
            "seed_ids": " ".join(str(r.seed) for r in done),
            "timesteps_min": min((r.timesteps for r in done), default=None),
            "timesteps_max": max((r.timesteps for r in done), default=None),
            "total_timesteps": _span([r.total_timesteps for r in runs if r.total_timesteps]),
            "final_mean": fin.mean, "final_std": fin.std,
            "average_mean": avg.mean, "average_std": avg.std,
            "params": n_params,
            "size_vs_mlp64_percent": 100.0 * n_params / base if n_params and base else None,
        })
    return rows


def _complete(row: dict) -> bool:
    return row["expected"] is None or row["seeds"] >= row["expected"]


def scn_vs_mlp_rows(training: list[dict]) -> list[dict]:
    """Section 2 (Table 1 style): best scn-* vs best mlp-* per (env, algo) by mean final reward,
    and the paper's same-size pair (scn-16 vs mlp-64, cnn-scn-8 vs cnn-mlp-512)."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for row in training:
        if row["seeds"] > 0 and math.isfinite(row["final_mean"]):
            groups[(row["env_id"], row["algo"])].append(row)
    out = []
    for (env_id, algo), rows in sorted(groups.items()):
        for prefix, (scn_label, mlp_label) in BASELINES.items():
            fam = {f: [r for r in rows if _prefix(r["policy"]) == prefix
                       and _family(r["policy"]) == f] for f in ("scn", "mlp")}
            if not fam["scn"] or not fam["mlp"]:
                continue
            pairs = [("best", max(fam["scn"], key=lambda r: r["final_mean"]),
                      max(fam["mlp"], key=lambda r: r["final_mean"]))]
            named = {r["policy"]: r for r in rows}
            if scn_label in named and mlp_label in named:
                same = f"{scn_label} vs {mlp_label}"
                if (pairs[0][1]["policy"], pairs[0][2]["policy"]) == (scn_label, mlp_label):
                    pairs[0] = (f"best, {same}", *pairs[0][1:])
                else:
                    pairs.append((same, named[scn_label], named[mlp_label]))
            for comparison, s, m in pairs:
                out.append({
                    "env_id": env_id, "algo": algo, "comparison": comparison,
                    "scn_policy": s["policy"], "scn_seeds": s["seeds"],
                    "mlp_policy": m["policy"], "mlp_seeds": m["seeds"],
                    "final_scn": s["final_mean"], "final_mlp": m["final_mean"],
                    "final_improvement_percent": metrics.improvement_percent(s["final_mean"],
                                                                       m["final_mean"]),
                    "average_scn": s["average_mean"], "average_mlp": m["average_mean"],
                    "average_improvement_percent": metrics.improvement_percent(s["average_mean"],
                                                                         m["average_mean"]),
                    "complete": _complete(s) and _complete(m),
                })
    return out


def curve_rows(inv: Inventory, algo: str, bins: int = CURVE_BINS) -> list[dict]:
    """Section 3: per env and policy, the across-seed mean and std of the binned learning curve
    of the finished runs (x = bin's right edge in env steps)."""
    runs = [r for r in inv.finished() if r.algo == algo and r.steps.size]
    out = []
    for env_id in sorted({r.env_id for r in runs}):
        env_runs = [r for r in runs if r.env_id == env_id]
        top = max(max(r.total_timesteps or 0, float(r.steps.max())) for r in env_runs)
        edges = metrics.timestep_grid(top, bins)
        for policy in sorted({r.policy for r in env_runs}, key=_policy_order):
            curves = np.stack([metrics.learning_curve(r.steps, r.returns, edges)
                               for r in env_runs if r.policy == policy])
            mean, std, n = metrics.curve_band(curves)
            for x, mu, sd, k in zip(edges[1:], mean, std, n, strict=True):
                out.append({"env_id": env_id, "policy": policy, "timesteps": x,
                            "mean_return": mu, "std_return": sd, "seeds": int(k)})
    return out


def _eval_values(evals: Iterable[Eval]) -> dict[int, float]:
    return {e.seed: e.mean_return for e in evals}


def robustness_rows(inv: Inventory) -> list[dict]:
    """Section 4: mean test return across seeds per noise kind and std, for the full policy of
    every (env, algo, policy) that has noisy evaluations; std 0 is its noise-free evaluation."""
    full = [e for e in inv.evals if e.module == "full"]
    groups = sorted({(e.env_id, e.algo, e.policy) for e in full if e.noise != "none"},
                    key=lambda k: (k[0], k[1], _policy_order(k[2])))
    out = []
    for env_id, algo, policy in groups:
        mine = [e for e in full if (e.env_id, e.algo, e.policy) == (env_id, algo, policy)]
        clean = _eval_values(e for e in mine if e.noise == "none")
        clean_mean = metrics.mean_std(list(clean.values())).mean
        for kind in ("action", "obs"):
            levels: dict[float, dict[int, float]] = defaultdict(dict)
            if clean:
                levels[0.0].update(clean)
            for e in mine:
                if e.noise == kind:
                    levels[e.noise_std][e.seed] = e.mean_return
            if not any(std > 0 for std in levels):
                continue
            for std in sorted(levels):
                ms = metrics.mean_std(list(levels[std].values()))
                out.append({"env_id": env_id, "algo": algo, "policy": policy, "noise": kind,
                            "noise_std": std, "seeds": ms.n, "mean_return": ms.mean,
                            "std_return": ms.std, "degradation_percent":
                            metrics.degradation_percent(ms.mean, clean_mean)})
    return out


def ablation_rows(training: list[dict]) -> list[dict]:
    """Section 5: per (env, algo) and scn-W, final reward of scn-W, linear and the ablation MLP
    mlp-W (an MLP with the label's width: the size of SCN's nonlinear module)."""
    by = {(r["env_id"], r["algo"], r["policy"]): r for r in training if r["seeds"] > 0}
    out = []
    for (env_id, algo, policy), row in sorted(by.items()):
        if _family(policy) != "scn":
            continue
        prefix = _prefix(policy)
        members = [("scn", row), ("linear", by.get((env_id, algo, prefix + "linear"))),
                   ("ablation-mlp", by.get((env_id, algo, policy.replace("scn-", "mlp-", 1))))]
        if all(r is None for _, r in members[1:]):
            continue
        for role, r in members:
            if r is None:
                continue
            out.append({"env_id": env_id, "algo": algo, "group": policy, "role": role,
                        "policy": r["policy"], "seeds": r["seeds"],
                        "final_mean": r["final_mean"], "final_std": r["final_std"],
                        "average_mean": r["average_mean"], "average_std": r["average_std"]})
    return out


def _pseudo_target(label: str, scn_labels: Sequence[str]) -> str | None:
    rest = label[len("pseudo-"):]
    if rest in scn_labels:
        return rest
    widths = re.findall(r"\d+", rest)
    if widths:
        guess = ("cnn-" if "cnn" in rest else "") + f"scn-{widths[-1]}"
        if guess in scn_labels:
            return guess
    return scn_labels[0] if len(scn_labels) == 1 else None


def learned_structure_rows(inv: Inventory) -> list[dict]:
    """Section 6 (noise-free evaluations): SCN-L as % of the Linear policy, SCN-N as % of the
    ablation MLP, pseudo-SCN (trained Linear + trained MLP, summed) as % of SCN; per-seed means
    are averaged first, then ``percent_of(subject, reference)``."""
    clean = [e for e in inv.evals if e.noise == "none"]
    pick: dict[tuple, dict[int, float]] = defaultdict(dict)
    for e in clean:
        pick[(e.env_id, e.algo, e.policy, e.module)][e.seed] = e.mean_return
    out = []
    for env_id, algo in sorted({(e.env_id, e.algo) for e in clean}):
        labels = {e.policy for e in clean if (e.env_id, e.algo) == (env_id, algo)}
        scns = sorted((p for p in labels if _family(p) == "scn"), key=_policy_order)
        tests = []
        for s in scns:
            pre = _prefix(s)
            tests.append(("SCN-L / Linear", (s, "linear"), (pre + "linear", "full")))
            tests.append(("SCN-N / ablation MLP", (s, "nonlinear"),
                          (s.replace("scn-", "mlp-", 1), "full")))
        for p in sorted(x for x in labels if x.startswith("pseudo-")):
            target = _pseudo_target(p, scns)
            tests.append(("pseudo-SCN / SCN", (p, "full"), (target or "scn-?", "full")))
        for test, (subj, smod), (ref, rmod) in tests:
            sv = pick.get((env_id, algo, subj, smod))
            if not sv:
                continue
            rv = pick.get((env_id, algo, ref, rmod), {})
            s_ms, r_ms = metrics.mean_std(list(sv.values())), metrics.mean_std(list(rv.values()))
            out.append({"env_id": env_id, "algo": algo, "test": test,
                        "subject": subj if smod == "full" else f"{subj} [{smod}]",
                        "subject_seeds": s_ms.n, "subject_mean": s_ms.mean,
                        "reference": ref, "reference_seeds": r_ms.n, "reference_mean": r_ms.mean,
                        "percent": metrics.percent_of(s_ms.mean, r_ms.mean)})
    return out


def aggregate_rows(inv: Inventory, training: list[dict], reps: int, seed: int) -> list[dict]:
    """Section 7, per algo over the envs that have both a finished scn-* and mlp-*.

    Scores: each run's final reward, min-max normalised per (env, algo) over all finished runs
    there. Runs per env: the lowest-seeded ``k`` runs, ``k`` the fewest any env has (rliable
    needs a ``[runs, envs]`` matrix; the row says ``k`` and how many there were).
    """
    finished = inv.finished()
    out = []
    for algo in sorted({r.algo for r in finished}):
        runs = [r for r in finished if r.algo == algo and math.isfinite(r.final)]
        envs = sorted(e for e in {r.env_id for r in runs}
                      if {_family(r.policy) for r in runs if r.env_id == e} >= {"scn", "mlp"})
        if len(envs) < 2:
            continue
        bounds = {e: (min(r.final for r in runs if r.env_id == e),
                      max(r.final for r in runs if r.env_id == e)) for e in envs}

        def scores(label_of: dict[str, str], envs=envs, runs=runs, bounds=bounds):
            cols = [sorted((r for r in runs if r.env_id == e and r.policy == label_of[e]),
                           key=lambda r: r.seed) for e in envs]
            k = min(len(c) for c in cols)
            mat = np.array([[r.final for r in c[:k]] for c in cols]).T  # [k, envs]
            norm = np.stack([metrics.minmax_normalise(mat[:, j], *bounds[e])
                             for j, e in enumerate(envs)], axis=1)
            return norm, k, sum(len(c) for c in cols)

        labels = [p for p in sorted({r.policy for r in runs}, key=_policy_order)
                  if all(any(r.policy == p and r.env_id == e for r in runs) for e in envs)]
        best = {}
        for fam in ("scn", "mlp"):
            rows = [t for t in training if t["algo"] == algo and t["seeds"] > 0
                    and _family(t["policy"]) == fam and _prefix(t["policy"]) == ""]
            if all(any(t["env_id"] == e for t in rows) for e in envs):
                best[f"best {fam}-*"] = {e: max((t for t in rows if t["env_id"] == e),
                                                key=lambda t: t["final_mean"])["policy"]
                                         for e in envs}
        subjects = {p: dict.fromkeys(envs, p) for p in labels} | best
        common = {"algo": algo, "envs": len(envs), "env_ids": " ".join(envs), "reps": reps,
                  "bootstrap_seed": seed, "normalisation": "per-env min-max over all runs"}
        mats = {name: scores(label_of) for name, label_of in subjects.items()}
        for name, (mat, k, n_all) in mats.items():
            ci = metrics.interval_estimate(mat, metrics.iqm, reps=reps, seed=seed)
            out.append({**common, "metric": "IQM", "policy": name, "runs_per_env": k,
                        "runs_available": n_all, "estimate": ci.estimate, "ci_low": ci.low,
                        "ci_high": ci.high, "ci_method": ci.method})
        pairs = [(s, m) for s in labels if _family(s) == "scn"
                 for m in labels if _family(m) == "mlp" and _prefix(m) == _prefix(s)]
        if len(best) == 2:
            pairs.append(("best scn-*", "best mlp-*"))
        for s, m in pairs:
            (xs, kx, nx), (ys, ky, ny) = mats[s], mats[m]
            ci = metrics.interval_estimate([xs, ys], metrics.probability_of_improvement, reps=reps,
                                     seed=seed)
            out.append({**common, "metric": "P(improvement)", "policy": f"{s} > {m}",
                        "runs_per_env": f"{kx}/{ky}", "runs_available": f"{nx}/{ny}",
                        "estimate": ci.estimate, "ci_low": ci.low, "ci_high": ci.high,
                        "ci_method": ci.method})
    return out


# == output helpers ============================================================================
def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.10g}"
    return str(v)


def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(rows[0]))
        for row in rows:
            w.writerow([_cell(v) for v in row.values()])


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


def _colours(labels: Iterable[str]) -> dict[str, Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {p: cmap(i % 10) for i, p in enumerate(sorted(set(labels), key=_policy_order))}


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
    fig.savefig(path, dpi=100, metadata={"Software": None})


# == figures ===================================================================================
def _plot_curves(rows: list[dict], algo: str, colours: dict, path: Path) -> None:
    from matplotlib.ticker import EngFormatter

    envs = sorted({r["env_id"] for r in rows})
    fig, axes = _figure(len(envs), 3)
    for ax, env_id in zip(axes, envs, strict=False):
        mine = [r for r in rows if r["env_id"] == env_id]
        for policy in sorted({r["policy"] for r in mine}, key=_policy_order):
            pts = [r for r in mine if r["policy"] == policy]
            x = np.array([r["timesteps"] for r in pts])
            mu = np.array([r["mean_return"] for r in pts])
            sd = np.array([r["std_return"] for r in pts])
            n = max(r["seeds"] for r in pts)
            ax.plot(x, mu, color=colours[policy], label=f"{policy} (n={n})", lw=1.5)
            ax.fill_between(x, mu - sd, mu + sd, color=colours[policy], alpha=0.2, lw=0)
        ax.set_title(env_id, fontsize=10)
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.set_ylabel("episodic return")
        ax.legend(fontsize=7)
    fig.suptitle(f"{algo}: mean over seeds, band ± 1 std", fontsize=11)
    _save(fig, path)


def _plot_robustness(rows: list[dict], colours: dict, path: Path) -> None:
    groups = sorted({(r["env_id"], r["algo"]) for r in rows})
    fig, axes = _figure(2 * len(groups), 2)
    for i, (env_id, algo) in enumerate(groups):
        for j, kind in enumerate(("action", "obs")):
            ax = axes[2 * i + j]
            mine = [r for r in rows if (r["env_id"], r["algo"], r["noise"]) ==
                    (env_id, algo, kind)]
            for policy in sorted({r["policy"] for r in mine}, key=_policy_order):
                pts = sorted((r for r in mine if r["policy"] == policy),
                             key=lambda r: r["noise_std"])
                x = np.array([r["noise_std"] for r in pts])
                mu = np.array([r["mean_return"] for r in pts])
                sd = np.array([r["std_return"] for r in pts])
                ax.plot(x, mu, "o-", color=colours[policy], label=policy, ms=3, lw=1.5)
                ax.fill_between(x, mu - sd, mu + sd, color=colours[policy], alpha=0.2, lw=0)
            ax.set_title(f"{env_id} ({algo}): {kind} noise", fontsize=10)
            ax.set_xlabel(f"{kind} noise std")
            ax.set_ylabel("mean test return")
            if mine:
                ax.legend(fontsize=7)
    _save(fig, path)


def _plot_ablation(rows: list[dict], colours: dict, path: Path) -> None:
    groups = sorted({(r["env_id"], r["algo"]) for r in rows})
    fig, axes = _figure(len(groups), 3)
    for ax, (env_id, algo) in zip(axes, groups, strict=False):
        mine = [r for r in rows if (r["env_id"], r["algo"]) == (env_id, algo)]
        labels = [f"{r['policy']}" if r["role"] != "ablation-mlp" else f"{r['policy']} (abl.)"
                  for r in mine]
        means = [r["final_mean"] for r in mine]
        errs = [0.0 if not math.isfinite(r["final_std"]) else r["final_std"] for r in mine]
        ax.bar(range(len(mine)), means, yerr=errs, capsize=3,
               color=[colours[r["policy"]] for r in mine])
        ax.set_xticks(range(len(mine)), labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(f"{env_id} ({algo})", fontsize=10)
        ax.set_ylabel("final reward (last 100 episodes)")
    _save(fig, path)


# == markdown ==================================================================================
def _seeds_cell(row: dict) -> str:
    if row["expected"] is None:
        return str(row["seeds"])
    mark = "" if _complete(row) else " *"
    return f"{row['seeds']}/{row['expected']}{mark}"


def _section_training(rows: list[dict]) -> str:
    body = _md_table(
        ["env", "algo", "policy", "seeds", "timesteps run", "final reward", "average reward",
         "params", "% of MLP-64"],
        [(r["env_id"], r["algo"], r["policy"], _seeds_cell(r),
          _span([v for v in (r["timesteps_min"], r["timesteps_max"]) if v is not None]) or "-",
          _pm(r["final_mean"], r["final_std"]), _pm(r["average_mean"], r["average_std"]),
          "n/a" if r["params"] is None else f"{r['params']:,}",
          _num(r["size_vs_mlp64_percent"])) for r in rows])
    text = ("## 1. Training results\n\nFinished runs only: mean ± sample std over seeds of the "
            "final reward (mean return of the last 100 training episodes) and the average "
            "episodic reward (mean over all training episodes). *timesteps run* is the env-step "
            "budget the finished runs actually ran. *params*: policy network parameters "
            "(Gaussian log-std excluded). Table: `training.csv`.\n\n" + body)
    if any(not _complete(r) for r in rows):
        text += ("\n\n\\* fewer finished seeds than the manifest expects: these means average "
                 "fewer seeds; see *Missing / incomplete / skipped*.")
    return text


def _bold_pair(a: float, b: float) -> tuple[str, str]:
    sa, sb = _num(a), _num(b)
    if math.isfinite(a) and math.isfinite(b) and a != b:
        return (f"**{sa}**", sb) if a > b else (sa, f"**{sb}**")
    return sa, sb


def _section_scn_vs_mlp(rows: list[dict]) -> str:
    table = []
    for r in rows:
        fs, fm = _bold_pair(r["final_scn"], r["final_mlp"])
        a_s, a_m = _bold_pair(r["average_scn"], r["average_mlp"])
        mark = "" if r["complete"] else " *"
        table.append((r["env_id"], r["algo"], r["comparison"],
                      f"{r['scn_policy']} vs {r['mlp_policy']}{mark}", fs, fm,
                      _num(r["final_improvement_percent"]), a_s, a_m,
                      _num(r["average_improvement_percent"])))
    text = ("## 2. SCN vs MLP\n\nPer env and algo, the best scn-* and the best mlp-* (by mean "
            "final reward over the sizes run) and, where both were run, the paper's same-size "
            "pair. % improvement = 100 (SCN - MLP) / |MLP|. Table: `scn_vs_mlp.csv`.\n\n")
    text += _md_table(["env", "algo", "comparison", "SCN vs MLP", "final SCN", "final MLP",
                       "final %", "average SCN", "average MLP", "average %"], table)
    summary = defaultdict(list)
    for r in rows:
        for part in r["comparison"].split(", "):
            summary[(r["algo"], part)].append(r)
    lines = []
    for (algo, comparison), rs in sorted(summary.items()):
        f = [r["final_improvement_percent"] for r in rs]
        a = [r["average_improvement_percent"] for r in rs]
        f_mean, a_mean = metrics.mean_std(f).mean, metrics.mean_std(a).mean
        lines.append(f"- {algo}, {comparison}: mean improvement over {len(rs)} env(s): final "
                     f"{_num(f_mean)}%, average {_num(a_mean)}%")
    if any(not r["complete"] for r in rows):
        lines.append("- \\* averages fewer seeds than the manifest expects")
    return text + "\n\n" + "\n".join(lines)


def _section_curves(algos: list[str]) -> str:
    text = ("## 3. Learning curves\n\nFinished runs. Each seed's training episodes are binned "
            f"by the env step at which they ended ({CURVE_BINS} bins; an empty bin holds the "
            "previous value); line = mean over seeds, band = ± 1 sample std over seeds. "
            + ("For ES the episodes are the population members' episodes, at the env-step "
               "count of their generation. " if "es" in algos else "")
            + "Data: `curves_<algo>.csv`.\n")
    for algo in algos:
        text += f"\n### {algo}\n\n![learning curves, {algo}](curves_{algo}.png)\n"
    return text


def _section_robustness(rows: list[dict]) -> str:
    worst = [r for r in rows if r["noise_std"] == max(
        x["noise_std"] for x in rows if (x["env_id"], x["algo"], x["noise"]) ==
        (r["env_id"], r["algo"], r["noise"]))]
    table = [(r["env_id"], r["algo"], r["noise"], _num(r["noise_std"], 3), r["policy"], r["seeds"],
              _pm(r["mean_return"], r["std_return"]), _num(r["degradation_percent"]))
             for r in worst]
    return ("## 4. Robustness\n\nMean test return of the full policy (mean of each seed's "
            "evaluation, band ± 1 std over seeds) against the std of Gaussian noise added at "
            "test time to the actions or to the observations; std 0 is the noise-free "
            "evaluation. Degradation = 100 (R(0) - R(std)) / |R(0)|. All levels: "
            "`robustness.csv`.\n\n![robustness](robustness.png)\n\nAt the largest noise "
            "level:\n\n" + _md_table(["env", "algo", "noise", "std", "policy", "seeds",
                                      "return", "degradation %"], table))


def _section_ablation(rows: list[dict]) -> str:
    table = [(r["env_id"], r["algo"], r["group"], r["role"], r["policy"], r["seeds"],
              _pm(r["final_mean"], r["final_std"]), _pm(r["average_mean"], r["average_std"]))
             for r in rows]
    return ("## 5. Ablation\n\nFinal reward of SCN, the Linear policy and the ablation MLP "
            "(mlp-W, the width of SCN's nonlinear module), mean ± std over seeds. Table: "
            "`ablation.csv`.\n\n![ablation](ablation.png)\n\n" +
            _md_table(["env", "algo", "SCN", "role", "policy", "seeds", "final reward",
                       "average reward"], table))


def _section_structure(rows: list[dict]) -> str:
    table = [(r["env_id"], r["algo"], r["test"], r["subject"], r["subject_seeds"],
              _num(r["subject_mean"]), r["reference"], r["reference_seeds"],
              _num(r["reference_mean"]), _num(r["percent"])) for r in rows]
    summary = defaultdict(list)
    for r in rows:  # a percentage of a negative reference has no meaning: left out
        if r["reference_mean"] > 0:
            summary[(r["algo"], r["test"])].append(r["percent"])
    lines = [f"- {algo}: {test.split(' / ')[0]} achieves {_num(metrics.mean_std(p).mean, 0)}% of "
             f"{test.split(' / ')[1]} (mean over {metrics.mean_std(p).n} env(s) with a positive "
             "reference return)"
             for (algo, test), p in sorted(summary.items())]
    return ("## 6. Learned structure\n\nNoise-free test returns (mean over each seed's "
            "evaluation, then over seeds). SCN-L / SCN-N: SCN run with its linear / nonlinear "
            "stream alone; pseudo-SCN: a trained Linear policy and a trained MLP summed. "
            "% = 100 subject / |reference| (meaningful for positive returns). Table: "
            "`learned_structure.csv`.\n\n" +
            _md_table(["env", "algo", "test", "subject", "seeds", "return", "reference",
                       "seeds", "return", "%"], table) + "\n\n" + "\n".join(lines))


def _section_aggregates(rows: list[dict]) -> str:
    table = [(r["algo"], r["metric"], r["policy"], r["envs"], r["runs_per_env"],
              _num(r["estimate"], 3), f"[{_num(r['ci_low'], 3)}, {_num(r['ci_high'], 3)}]")
             for r in rows]
    truncated = [r for r in rows if r["metric"] == "IQM" and
                 r["runs_per_env"] * r["envs"] < r["runs_available"]]
    text = ("## 7. Aggregates across envs\n\nFinal reward of each finished run, normalised per "
            "(env, algo) by min-max over all finished runs of that env and algo, so each env "
            "spans [0, 1]. IQM (interquartile mean over runs x envs, rliable) and probability "
            "of improvement P(X > Y) (per env over run pairs, ties 1/2, averaged over envs), "
            f"with 95% stratified-bootstrap percentile intervals ({rows[0]['reps']} "
            f"replications, seed {rows[0]['bootstrap_seed']}; {rows[0]['ci_method']}). "
            "*best scn-\\** / *best mlp-\\**: in each env the size with the best mean final "
            "reward. Table: `aggregates.csv`.\n\n")
    text += _md_table(["algo", "metric", "policy", "envs", "runs / env", "estimate", "95% CI"],
                      table)
    if truncated:
        text += ("\n\nRuns per env = the fewest any env has (the lowest seeds); "
                 + ", ".join(f"{r['algo']} {r['policy']}: {r['runs_per_env']} of "
                             f"{r['runs_available']} runs used over {r['envs']} envs"
                             for r in truncated))
    return text


def _budget(total: int | None) -> str:
    return "?" if total is None else f"{total:,}"


def _section_problems(inv: Inventory) -> str:
    parts = []
    if inv.missing:
        parts.append("### Missing runs (in the manifest, no run directory)\n\n" + _md_table(
            ["env", "algo", "policy", "seed", "path", "note"],
            [(m["env_id"], m["algo"], m["policy"], m["seed"], f"`{m['path']}`", m["note"])
             for m in sorted(inv.missing, key=lambda m: m["path"])]))
    incomplete = [r for r in inv.runs if r.status == "incomplete"]
    if incomplete:
        parts.append("### Incomplete runs (no summary.json; excluded from the tables)\n\n" +
                     _md_table(["env", "algo", "policy", "seed", "path", "timesteps reached"],
                               [(r.env_id, r.algo, r.policy, r.seed, f"`{r.rel}`",
                                 f"{r.timesteps:,} / {_budget(r.total_timesteps)}")
                                for r in incomplete]))
    failed = [r for r in inv.runs if r.status == "failed"]
    if failed:
        parts.append("### Failed runs (excluded from the tables)\n\n" + _md_table(
            ["env", "algo", "policy", "seed", "path", "reason"],
            [(r.env_id, r.algo, r.policy, r.seed, f"`{r.rel}`", r.reason) for r in failed]))
    if inv.skipped:
        parts.append("### Skipped files and directories\n\n" + _md_table(
            ["path", "reason"], [(f"`{p}`", reason.replace("|", "\\|"))
                                 for p, reason in inv.skipped]))
    if inv.missing_evals:
        parts.append("### Missing evaluations (in the manifest, no file)\n\n" + _md_table(
            ["path", "env", "algo", "policy", "seed", "module", "noise", "std", "note"],
            [(f"`{e['path']}`", e.get("env_id", ""), e.get("algo", ""),
              e.get("policy", e.get("label", "")), e.get("seed", ""), e.get("module", ""),
              e.get("noise", ""), e.get("noise_std", ""),
              f"failed: {e['error']}" if e.get("error") else "") for e in inv.missing_evals]))
    if inv.unlisted:
        parts.append("### Runs not in the manifest (included)\n\n" +
                     "\n".join(f"- `{p}`" for p in inv.unlisted))
    if inv.notes:
        parts.append("### Notes\n\n" + "\n".join(f"- {n}" for n in inv.notes))
    if not parts:
        return "## 8. Missing / incomplete / skipped\n\nNothing: every run and file was used."
    return "## 8. Missing / incomplete / skipped\n\n" + "\n\n".join(parts)


# == entry point ===============================================================================
def write_report(runs_dir: Path, out_dir: Path, *, reps: int = metrics.BOOTSTRAP_REPS,
                 seed: int = metrics.BOOTSTRAP_SEED) -> Path:
    """Write ``out_dir/report.md`` with its CSV tables and PNG figures; returns its path.

    Args:
        runs_dir: the runs directory (read only).
        out_dir: where the report goes (created; may lie inside ``runs_dir``, which is then
            not read as runs). Earlier report files of the same names there are replaced.
        reps: bootstrap replications of the aggregate intervals.
        seed: bootstrap seed.

    Raises:
        ScnError: ``runs_dir`` is not a directory, ``out_dir`` is ``runs_dir``, or matplotlib /
            rliable are not installed.
    """
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    require("matplotlib", "report", "scn report")
    require("rliable", "report", "scn report")
    if not runs_dir.is_dir():
        raise ScnError(f"runs directory {runs_dir} does not exist or is not a directory")
    if out_dir.resolve() == runs_dir.resolve():
        raise ScnError(f"the report needs its own folder, not the runs directory {runs_dir}: "
                       f"e.g. {runs_dir / 'report'}")
    inv = load_inventory(runs_dir, out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.iterdir():
        if old.is_file() and _OUTPUTS.fullmatch(old.name):
            old.unlink()

    keys = {r.key for r in inv.runs} | set(inv.expected or ())
    params = _param_counts(inv.runs, keys, runs_dir) if keys else {}
    colours = _colours([r.policy for r in inv.runs] + [e.policy for e in inv.evals]
                       + [k[2] for k in keys])
    title = f"# SCN report: {inv.experiment}" if inv.experiment else "# SCN report"
    finished = inv.finished()
    budget = _span([r.timesteps for r in finished])
    sections = [title + f"\n\nRuns directory: `{runs_dir}`. {len(finished)} finished run(s)"
                + (f", {budget} env steps each" if budget else "")
                + f"; {len(inv.evals)} evaluation(s)."
                + ("" if inv.expected is None else
                   f" Manifest: {sum(inv.expected.values())} run(s) expected.")]

    training = training_rows(inv, params)
    if training:
        _write_csv(out_dir / "training.csv", training)
        sections.append(_section_training(training))
    vs = scn_vs_mlp_rows(training)
    if vs:
        _write_csv(out_dir / "scn_vs_mlp.csv", vs)
        sections.append(_section_scn_vs_mlp(vs))
    algos = []
    for algo in sorted({r.algo for r in finished}):
        rows = curve_rows(inv, algo)
        if rows:
            algos.append(algo)
            _write_csv(out_dir / f"curves_{algo}.csv", rows)
            _plot_curves(rows, algo, colours, out_dir / f"curves_{algo}.png")
    if algos:
        sections.append(_section_curves(algos))
    rob = robustness_rows(inv)
    if rob:
        _write_csv(out_dir / "robustness.csv", rob)
        _plot_robustness(rob, colours, out_dir / "robustness.png")
        sections.append(_section_robustness(rob))
    abl = ablation_rows(training)
    if abl:
        _write_csv(out_dir / "ablation.csv", abl)
        _plot_ablation(abl, colours, out_dir / "ablation.png")
        sections.append(_section_ablation(abl))
    struct = learned_structure_rows(inv)
    if struct:
        _write_csv(out_dir / "learned_structure.csv", struct)
        sections.append(_section_structure(struct))
    agg = aggregate_rows(inv, training, reps, seed)
    if agg:
        _write_csv(out_dir / "aggregates.csv", agg)
        sections.append(_section_aggregates(agg))
    sections.append(_section_problems(inv))
    path = out_dir / "report.md"
    path.write_text("\n\n".join(sections) + "\n")
    return path
