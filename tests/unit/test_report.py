"""write_report on a runs directory built by hand: the numbers in its tables, its figures, what
it lists as missing / incomplete / skipped, and that it leaves RUNS_DIR untouched."""

import csv
import hashlib
import json
import math
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from scn.errors import ScnError
from scn.experiments.report import ablation_rows, load_inventory, training_rows, write_report
from scn.experiments.report.load import Inventory, Run
from scn.experiments.report.markdown import section_structure
from scn.experiments.report.rows import StructureRow, TrainingRow
from scn.policies import ActionSpace, count_params, make_policy, save_policy

PIL = pytest.importorskip("PIL.Image")
pytest.importorskip("matplotlib")
pytest.importorskip("rliable")

OBS, ACT = (5,), ActionSpace.box(2)
EPISODES, EP_LEN = 150, 1000
# (env, policy) -> per seed (c, d): 50 episodes returning c, then 100 returning d, so that
# final reward = d and average episodic reward = (50 c + 100 d) / 150
RUNS = {
    ("EnvA-v0", "scn-16"): {1: (0, 300), 2: (0, 500)},
    ("EnvA-v0", "mlp-64"): {1: (200, 200), 2: (200, 200)},
    ("EnvA-v0", "linear"): {1: (100, 100), 2: (140, 140)},
    ("EnvA-v0", "mlp-16"): {1: (50, 50), 2: (70, 70)},
    ("EnvB-v0", "scn-16"): {1: (30, 90), 2: (30, 110)},
    ("EnvB-v0", "mlp-64"): {1: (100, 100), 2: (100, 140)},
}
# policy files (seed 1) only for EnvA's policies and EnvB's scn-16: EnvB's mlp-64 count is
# built from the spaces in EnvB's scn-16 file
POLICY_FILES = {k for k in RUNS if k[0] == "EnvA-v0"} | {("EnvB-v0", "scn-16")}


def run_path(env, policy, seed, algo="ppo"):
    return f"{env.replace('/', '_')}/{algo}/{policy}/seed-{seed}"


def write_run(root, env, policy, seed, returns, finished=True, algo="ppo", policy_file=False):
    d = root / run_path(env, policy, seed, algo)
    d.mkdir(parents=True)
    cfg = {"algo": algo, "env_id": env, "policy": policy, "seed": seed,
           "total_timesteps": EPISODES * EP_LEN}
    (d / "config.json").write_text(json.dumps(cfg))
    with open(d / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "return", "length"])
        for i, r in enumerate(returns):
            w.writerow([(i + 1) * EP_LEN, r, EP_LEN])
    with open(d / "progress.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "timesteps", "episodes"])
        for i in range(0, len(returns), 10):
            w.writerow([i // 10 + 1, (i + 10) * EP_LEN, i + 10])
    if policy_file:
        pol = make_policy(policy, algo, OBS, ACT)
        save_policy(d / "policy.scn", pol, pol.init(jax.random.key(seed)))
    if finished:
        (d / "summary.json").write_text(json.dumps({
            "timesteps": len(returns) * EP_LEN, "status": "finished", "episodes": len(returns)}))
    return d


def write_eval(root, env, policy, seed, mean, module="full", noise="none", std=0.0):
    name = f"{env}_{policy}_{module}_{noise}_{std}_seed{seed}.json"
    path = root / "evals" / env / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({
        "env_id": env, "algo": "ppo", "policy": policy, "seed": seed, "module": module,
        "noise": noise, "noise_std": std, "episodes": 10, "mean_return": mean, "std_return": 1.0,
        "returns": [mean] * 10, "sources": [run_path(env, policy, seed)]}))
    return path.relative_to(root).as_posix()


# evals: (policy, module, noise, std) -> per-seed mean returns
EVALS = {
    ("scn-16", "full", "none", 0.0): (400, 420),
    ("mlp-64", "full", "none", 0.0): (200, 220),
    ("scn-16", "full", "action", 0.1): (380, 400),
    ("scn-16", "full", "action", 0.2): (300, 340),
    ("mlp-64", "full", "action", 0.1): (150, 170),
    ("mlp-64", "full", "action", 0.2): (100, 100),
    ("scn-16", "full", "obs", 0.1): (410, 410),
    ("mlp-64", "full", "obs", 0.1): (100, 120),
    ("scn-16", "linear", "none", 0.0): (100, 120),
    ("linear", "full", "none", 0.0): (200, 240),
    ("scn-16", "nonlinear", "none", 0.0): (10, 14),
    ("mlp-16", "full", "none", 0.0): (100, 140),
    ("pseudo-scn-16", "full", "none", 0.0): (41, 41),
}


def build_runs_dir(root: Path) -> Path:
    cells, evaluations = [], []
    for (env, policy), seeds in RUNS.items():
        for seed, (c, d) in seeds.items():
            write_run(root, env, policy, seed, [c] * 50 + [d] * 100,
                      policy_file=seed == 1 and (env, policy) in POLICY_FILES)
            cells.append({"algo": "ppo", "env_id": env, "policy": policy, "seed": seed,
                          "total_timesteps": EPISODES * EP_LEN,
                          "path": run_path(env, policy, seed)})
    # in the manifest: one run never started, one killed at 40 of 150 episodes (a torn last line)
    cells.append({"algo": "ppo", "env_id": "EnvB-v0", "policy": "mlp-64", "seed": 3,
                  "total_timesteps": EPISODES * EP_LEN, "path": run_path("EnvB-v0", "mlp-64", 3)})
    d = write_run(root, "EnvB-v0", "scn-16", 3, [1000.0] * 40, finished=False)
    with open(d / "episodes.csv", "a") as f:
        f.write("41000,12")
    cells.append({"algo": "ppo", "env_id": "EnvB-v0", "policy": "scn-16", "seed": 3,
                  "total_timesteps": EPISODES * EP_LEN, "path": run_path("EnvB-v0", "scn-16", 3)})
    # a run the sweep recorded as failed (its process died with an error line)
    write_run(root, "EnvB-v0", "mlp-64", 4, [5.0] * 5, finished=False)
    cells.append({"algo": "ppo", "env_id": "EnvB-v0", "policy": "mlp-64", "seed": 4,
                  "total_timesteps": EPISODES * EP_LEN, "path": run_path("EnvB-v0", "mlp-64", 4),
                  "status": "failed", "error": "scn: error: PPO loss became NaN"})
    # corrupt: a config that is not JSON, and a finished run whose episodes.csv is garbage
    bad = root / run_path("EnvA-v0", "mlp-64", 9)
    bad.mkdir(parents=True)
    (bad / "config.json").write_text("{not json")
    garbage = write_run(root, "EnvA-v0", "linear", 8, [1.0, 2.0])
    (garbage / "episodes.csv").write_text("timesteps,return,length\n1000,abc,1000\n2000,2,1000\n")
    for (policy, module, noise, std), values in EVALS.items():
        for seed, mean in zip((1, 2), values, strict=True):
            rel = write_eval(root, "EnvA-v0", policy, seed, mean, module, noise, std)
            evaluations.append({"env_id": "EnvA-v0", "algo": "ppo", "policy": policy,
                                "seed": seed, "module": module, "noise": noise,
                                "noise_std": std, "path": rel})
    evaluations.append({"env_id": "EnvA-v0", "algo": "ppo", "policy": "scn-16", "seed": 3,
                        "module": "full", "noise": "none", "noise_std": 0.0,
                        "path": "evals/EnvA-v0/never-written.json"})
    (root / "evals" / "EnvA-v0" / "foreign.json").write_text("[1, 2, 3]")
    (root / "notes.txt").write_text("not a run")
    (root / "sweep.json").write_text(json.dumps(
        {"experiment": "fixture", "cells": cells, "evaluations": evaluations}))
    return root


def snapshot(root: Path, exclude: Path | None = None) -> dict[str, tuple[str, int]]:
    out = {}
    for p in sorted(root.rglob("*")):
        if exclude is not None and (p == exclude or exclude in p.parents):
            continue
        st = p.stat()
        out[p.relative_to(root).as_posix()] = (
            hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir", st.st_mtime_ns)
    return out


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def row(rows, **match):
    """The one CSV row whose columns equal ``match`` (numbers compared as floats)."""
    def eq(cell, v):
        return float(cell) == v if isinstance(v, float) else cell == str(v)

    found = [r for r in rows if all(eq(r[k], v) for k, v in match.items())]
    assert len(found) == 1, (match, found)
    return found[0]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = build_runs_dir(tmp_path_factory.mktemp("runs"))
    before = snapshot(root)
    out = tmp_path_factory.mktemp("out") / "report"
    md = write_report(root, out, reps=500)
    return root, out, md, before


def count(policy):
    return count_params(make_policy(policy, "ppo", OBS, ACT)).network


def test_training_table(report):
    _, out, _, _ = report
    rows = read_csv(out / "training.csv")
    scn = row(rows, env_id="EnvA-v0", policy="scn-16")
    assert (scn["seeds"], scn["expected"], scn["seed_ids"]) == ("2", "2", "1 2")
    assert float(scn["final_mean"]) == 400.0
    assert float(scn["final_std"]) == pytest.approx(100 * math.sqrt(2))
    assert float(scn["average_mean"]) == pytest.approx((2 / 3) * 400)
    assert scn["timesteps_max"] == "150000" and scn["total_timesteps"] == "150000"
    # hand count (obs 5, act 2): SCN-16 = 5*16+16 + 16*16+16 + 16*2 (no out bias) + 5*2+2
    assert int(scn["params"]) == 412 == count("scn-16")
    assert int(row(rows, env_id="EnvA-v0", policy="mlp-64")["params"]) == 4674
    assert float(scn["size_vs_mlp64_percent"]) == pytest.approx(100 * 412 / 4674)
    # EnvB's mlp-64 has no policy.scn: counted from the spaces in EnvB's scn-16 policy file
    assert int(row(rows, env_id="EnvB-v0", policy="mlp-64")["params"]) == 4674
    b_scn = row(rows, env_id="EnvB-v0", policy="scn-16")
    assert (b_scn["seeds"], b_scn["expected"], b_scn["incomplete"]) == ("2", "3", "1")
    assert float(b_scn["final_mean"]) == 100.0  # the unfinished seed is not averaged in
    b_mlp = row(rows, env_id="EnvB-v0", policy="mlp-64")
    assert (b_mlp["seeds"], b_mlp["expected"], b_mlp["missing"], b_mlp["failed"]) == (
        "2", "4", "1", "1")
    # seed 1: 150 episodes of 100; seed 2: 50 of 100 then 100 of 140
    assert float(b_mlp["average_mean"]) == pytest.approx((100 + (50 * 100 + 100 * 140) / 150) / 2)


def test_scn_vs_mlp_table(report):
    _, out, _, _ = report
    rows = read_csv(out / "scn_vs_mlp.csv")
    a = row(rows, env_id="EnvA-v0")
    assert a["comparison"] == "best, scn-16 vs mlp-64"
    assert (a["scn_policy"], a["mlp_policy"]) == ("scn-16", "mlp-64")  # mlp-64 beats mlp-16
    assert float(a["final_improvement_percent"]) == pytest.approx(100.0)  # 400 vs 200
    assert float(a["average_improvement_percent"]) == pytest.approx(100 * (800 / 3 - 200) / 200)
    b = row(rows, env_id="EnvB-v0")
    assert float(b["final_improvement_percent"]) == pytest.approx(100 * (100 - 120) / 120)
    assert b["complete"] == "false" and a["complete"] == "true"
    # SCN finals 300, 500 against 200, 200: of the 6 splits of the pooled four, 2 give |diff|
    # >= 200; the bootstrap's SCN means are 300, 400 or 500, so the diff's interval is [100, 300]
    assert float(a["final_p"]) == pytest.approx(1 / 3)
    assert (float(a["final_diff_low"]), float(a["final_diff_high"])) == (100.0, 300.0)
    # the curve average: per 10-episode iteration, the mean of the last <= 100 episodes
    curves = {}
    for policy, seeds in (("scn-16", RUNS[("EnvA-v0", "scn-16")]),
                          ("mlp-64", RUNS[("EnvA-v0", "mlp-64")])):
        per_seed = []
        for c, d in seeds.values():
            eps = [c] * 50 + [d] * 100
            per_seed.append(np.mean([np.mean(eps[max(0, n - 100):n]) for n in range(10, 151, 10)]))
        curves[policy] = np.mean(per_seed)
    assert float(a["curve_scn"]) == pytest.approx(curves["scn-16"])
    assert float(a["curve_mlp"]) == pytest.approx(curves["mlp-64"]) == pytest.approx(200.0)
    assert float(a["curve_improvement_percent"]) == pytest.approx(
        100 * (curves["scn-16"] - 200) / 200)
    assert 0 < float(a["curve_p"]) <= 1 and 0 < float(a["average_p"]) <= 1
    text = (out / "report.md").read_text()
    stats = text[text.index("### Per-task statistics"):text.index("## 3.")]
    assert "| EnvA-v0 | ppo | best, scn-16 vs mlp-64 | scn-16 vs mlp-64 | 1 2 | 200.0 | " \
           "[100.0, 300.0] | 0.333 |" in stats
    training = read_csv(out / "training.csv")
    assert float(row(training, env_id="EnvA-v0", policy="scn-16")["curve_mean"]) == \
        pytest.approx(curves["scn-16"])


def test_learning_curves(report):
    _, out, _, _ = report
    assert PIL.open(out / "curves_ppo.png").size[0] > 100
    rows = read_csv(out / "curves_ppo.csv")
    scn = [r for r in rows if (r["env_id"], r["policy"]) == ("EnvB-v0", "scn-16")]
    assert len(scn) == 50  # bins of 3000 steps = 3 episodes
    assert float(scn[0]["timesteps"]) == 3000.0 and float(scn[0]["mean_return"]) == 30.0
    assert float(scn[-1]["mean_return"]) == 100.0
    assert float(scn[-1]["std_return"]) == pytest.approx(10 * math.sqrt(2))
    assert scn[-1]["seeds"] == "2"


def test_robustness(report):
    _, out, _, _ = report
    PIL.open(out / "robustness.png").verify()
    rows = read_csv(out / "robustness.csv")
    r = row(rows, policy="scn-16", noise="action", noise_std=0.1)
    assert (float(r["mean_return"]), r["seeds"]) == (390.0, "2")
    assert float(r["degradation_percent"]) == pytest.approx(100 * (410 - 390) / 410)
    clean = row(rows, policy="mlp-64", noise="obs", noise_std=0.0)  # noise-free point, both panels
    assert float(clean["mean_return"]) == 210.0 and float(clean["degradation_percent"]) == 0.0
    assert float(row(rows, policy="mlp-64", noise="obs", noise_std=0.1)["mean_return"]) == 110.0
    assert {r["policy"] for r in rows} == {"scn-16", "mlp-64"}  # no noisy evals of the others
    # SCN-16 degrades less in all three noisy cells (action 0.1, 0.2; obs 0.1)
    assert "PPO: SCN-16 degrades less than MLP-64 in 3 of 3" in (out / "report.md").read_text()


def test_robustness_tally_counts_the_cells_where_scn_degrades_less():
    from scn.experiments.report.markdown import robustness_tally
    from scn.experiments.report.rows import RobustnessRow

    def r(env, policy, noise, std, degradation, algo="ppo"):
        return RobustnessRow(env, algo, policy, noise, std, 3, 0.0, 0.0, degradation)

    rows = [r("A", "scn-16", "none", 0.0, 0.0), r("A", "mlp-64", "none", 0.0, 0.0),
            r("A", "scn-16", "action", 0.5, 10.0), r("A", "mlp-64", "action", 0.5, 30.0),
            r("A", "scn-16", "obs", 0.5, 40.0), r("A", "mlp-64", "obs", 0.5, 20.0),
            r("B", "scn-16", "obs", 0.5, 5.0), r("B", "mlp-64", "obs", 0.5, 5.0),  # a tie
            r("C", "scn-16", "obs", 0.5, 1.0),  # no MLP-64 to compare with: not a cell
            r("A", "scn-16", "obs", 0.5, 1.0, "es"), r("A", "mlp-64", "obs", 0.5, 2.0, "es")]
    assert robustness_tally(rows) == (
        "ES: SCN-16 degrades less than MLP-64 in 1 of 1 (env, noise, std > 0) cells.\n"
        "PPO: SCN-16 degrades less than MLP-64 in 1 of 3 (env, noise, std > 0) cells.")
    assert robustness_tally([x for x in rows if x.policy == "scn-16"]) == ""


def test_ablation(report):
    _, out, _, _ = report
    PIL.open(out / "ablation.png").verify()
    rows = read_csv(out / "ablation.csv")
    assert {r["env_id"] for r in rows} == {"EnvA-v0"}  # EnvB has no linear / mlp-16 runs
    assert {r["role"]: float(r["final_mean"]) for r in rows} == {
        "scn": 400.0, "linear": 120.0, "ablation-mlp": 60.0}


def _finished(env, policy, seed, final, algo="ppo"):
    """A finished run whose training episodes all returned ``final``."""
    return Run(f"{env}/{algo}/{policy}/seed-{seed}", env, algo, policy, seed, 100, "finished",
               100, np.arange(1, 11) * 10, np.full(10, final))


def test_ablation_leaves_out_a_size_sweep_scn_beside_a_complete_one():
    runs = [_finished("EnvA-v0", p, seed, f) for p, f in (
        ("scn-16", 400.0), ("scn-32", 500.0), ("linear", 120.0), ("mlp-16", 60.0))
        for seed in (1, 2)]

    def groups(kept):
        rows = training_rows(Inventory(runs=kept), {})
        return {(r.group, r.role) for r in ablation_rows(rows, kept)}

    assert groups(runs) == {("scn-16", "scn"), ("scn-16", "linear"), ("scn-16", "ablation-mlp")}
    # with no SCN complete, each SCN with a part stays (a Linear-only ablation)
    assert groups([r for r in runs if r.policy != "mlp-16"]) == {
        ("scn-16", "scn"), ("scn-16", "linear"), ("scn-32", "scn"), ("scn-32", "linear")}


def test_ablation_averages_a_group_over_the_seeds_all_its_members_ran():
    """SCN-16 on seeds 1-5 (seeds 4-5 far ahead) beside Linear and MLP-16 on seeds 1-3: the
    group compares seeds 1-3, SCN-16's mean over those."""
    runs = ([_finished("EnvA-v0", "scn-16", s, 100.0 if s <= 3 else 900.0) for s in range(1, 6)]
            + [_finished("EnvA-v0", p, s, 200.0) for p in ("linear", "mlp-16") for s in (1, 2, 3)])
    rows = ablation_rows(training_rows(Inventory(runs=runs), {}), runs)
    assert {r.role: (r.seeds, r.final_mean) for r in rows} == {
        "scn": (3, 100.0), "linear": (3, 200.0), "ablation-mlp": (3, 200.0)}


def test_learned_structure(report):
    _, out, _, _ = report
    rows = read_csv(out / "learned_structure.csv")
    lin = row(rows, test="SCN-L / Linear")
    assert (float(lin["subject_mean"]), float(lin["reference_mean"])) == (110.0, 220.0)
    assert float(lin["percent"]) == pytest.approx(50.0)
    assert float(row(rows, test="SCN-N / ablation MLP")["percent"]) == pytest.approx(10.0)
    pseudo = row(rows, test="pseudo-SCN / SCN")
    assert pseudo["reference"] == "scn-16" and float(pseudo["percent"]) == pytest.approx(10.0)


def test_learned_structure_compares_the_seeds_both_sides_have(tmp_path):
    """An archive holds SCN-16's noise-free evaluations for seeds 1-3 (from the robustness set)
    but the pseudo-SCN of seed 1 only: the pseudo-SCN / SCN percentage is of seed 1's SCN."""
    from scn.experiments.report.tables import learned_structure_rows

    for seed, mean in ((1, 100.0), (2, 300.0), (3, 500.0)):
        write_eval(tmp_path, "EnvA-v0", "scn-16", seed, mean)
    write_eval(tmp_path, "EnvA-v0", "pseudo-scn-16", 1, 50.0)
    pseudo = next(r for r in learned_structure_rows(load_inventory(tmp_path))
                  if r.test == "pseudo-SCN / SCN")
    assert (pseudo.subject_seeds, pseudo.reference_seeds) == (1, 1)
    assert (pseudo.reference_mean, pseudo.percent) == (100.0, pytest.approx(50.0))


def test_aggregates(report):
    _, out, _, _ = report
    rows = read_csv(out / "aggregates.csv")
    # normalised finals over the runs of scn-16 and mlp-64 (linear and mlp-16,
    # at 50-140, are not aggregated and do not lower EnvA's bounds): EnvA 200..500: scn 1/3, 1;
    # EnvB 90..140: scn 0, 0.4; the IQM of four scores is the mean of the middle two
    iqm = row(rows, metric="IQM", policy="scn-16")
    assert float(iqm["estimate"]) == pytest.approx((1 / 3 + 0.4) / 2)
    assert float(iqm["ci_low"]) <= float(iqm["estimate"]) <= float(iqm["ci_high"])
    assert iqm["envs"] == "2" and iqm["runs_per_env"] == "2"
    poi = row(rows, metric="P(improvement)", policy="scn-16 > mlp-64")
    assert float(poi["estimate"]) == pytest.approx((1.0 + 0.25) / 2)
    assert {r["policy"] for r in rows if r["metric"] == "IQM"} == {
        "scn-16", "mlp-64", "best scn-*", "best mlp-*"}  # linear and mlp-16 only ran on EnvA


def test_markdown_lists_problems_and_embeds_figures(report):
    _, out, md, _ = report
    assert md == out / "report.md"
    text = md.read_text()
    for png in ("curves_ppo.png", "robustness.png", "ablation.png"):
        assert f"]({png})" in text
    problems = text[text.index("## 8. Missing"):]
    assert "EnvB-v0/ppo/mlp-64/seed-3" in problems  # missing
    assert "EnvB-v0/ppo/scn-16/seed-3" in problems and "40,000 / 150,000" in problems
    failed = problems[problems.index("### Failed"):]
    assert "EnvB-v0/ppo/mlp-64/seed-4" in failed and "PPO loss became NaN" in failed
    assert "EnvA-v0/ppo/mlp-64/seed-9" in problems and "corrupt config.json" in problems
    assert "EnvA-v0/ppo/linear/seed-8" in problems and "corrupt episodes.csv" in problems
    assert "evals/EnvA-v0/foreign.json" in problems
    assert "evals/EnvA-v0/never-written.json" in problems
    assert "| EnvB-v0 | ppo | scn-16 | 2/3 * |" in text
    assert "150000" in text  # the budget run


def test_unfinished_run_drops_its_torn_last_line(report):
    root = report[0]
    run = next(r for r in load_inventory(root).runs if r.status == "incomplete")
    assert (run.rel, run.timesteps, run.returns.size) == (run_path("EnvB-v0", "scn-16", 3),
                                                          40_000, 40)


def test_runs_dir_untouched(report):
    root, _, _, before = report
    assert snapshot(root) == before


def test_out_dir_inside_runs_dir_is_not_read_as_runs(tmp_path):
    root = tmp_path / "runs"
    write_run(root, "EnvA-v0", "scn-16", 1, [1.0] * 10)
    write_run(root, "EnvA-v0", "mlp-64", 1, [2.0] * 10)
    before = snapshot(root)
    out = root / "report"
    write_report(root, out, reps=50)
    (out / "config.json").write_text("{}")  # would be a corrupt run if the report dir were read
    text = write_report(root, out, reps=50).read_text()
    assert "report" not in text[text.index("## 8."):]
    assert snapshot(root, exclude=out) == before
    rows = read_csv(out / "training.csv")
    assert [r["expected"] for r in rows] == ["", ""]  # no manifest: nothing expected
    assert not (out / "aggregates.csv").exists()  # one env only


def test_empty_runs_dir(tmp_path):
    (tmp_path / "runs").mkdir()
    text = write_report(tmp_path / "runs", tmp_path / "out").read_text()
    assert "## 1." not in text and "## 8. Missing" in text
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["report.md"]


def test_sections_without_data_are_left_out(tmp_path):
    root = tmp_path / "runs"
    for env in ("EnvA-v0", "EnvB-v0"):
        for policy, ret in (("scn-16", 3.0), ("mlp-64", 2.0)):
            write_run(root, env, policy, 1, [ret] * 10, algo="es")
    out = tmp_path / "out"
    out.mkdir()
    (out / "robustness.csv").write_text("stale")  # from an earlier report that had evaluations
    text = write_report(root, out, reps=50).read_text()
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert headings == ["## 1. Training results", "## 2. SCN vs MLP", "## 3. Learning curves",
                        "## 7. Aggregates across envs", "## 8. Missing / incomplete / skipped"]
    assert "For ES the episodes are the population members'" in text
    assert sorted(p.name for p in out.iterdir()) == [
        "aggregates.csv", "curves_es.csv", "curves_es.png", "report.md", "scn_vs_mlp.csv",
        "settings.csv", "training.csv"]


def test_refuses_runs_dir_as_out_dir_and_missing_runs_dir(tmp_path):
    with pytest.raises(ScnError, match="own folder"):
        write_report(tmp_path, tmp_path)
    with pytest.raises(ScnError, match="does not exist"):
        write_report(tmp_path / "nope", tmp_path / "out")


def test_missing_matplotlib_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` fail
    with pytest.raises(ScnError, match=r"scn\[report\]"):
        write_report(tmp_path, tmp_path / "out")


def test_learned_structure_summary_leaves_out_negative_and_near_zero_references():
    def row(env, subject_mean, reference_mean):
        return StructureRow(**{
            "env_id": env, "algo": "ppo", "test": "SCN-L / Linear", "subject": "scn-16",
            "subject_seeds": 1, "subject_mean": subject_mean, "reference": "linear",
            "reference_seeds": 1, "reference_mean": reference_mean,
            "percent": 100 * subject_mean / abs(reference_mean)})

    # C's Linear returns 0.1 beside SCN's 654: 654,000% says nothing and is left out
    text = section_structure([row("A", 50.0, 100.0), row("B", 30.0, -10.0),
                              row("C", 654.0, 0.1)])
    assert "SCN-L achieves 50% of Linear (mean over 1 env(s) whose reference return is above 5%" \
        in text
    assert "| B |" in text and "| C |" in text  # the rows themselves stay in the table


def test_run_directory_being_created_is_not_read(tmp_path):
    """A run directory is built as ``.NAME.tmp-PID`` and renamed into place: not a run yet."""
    root = tmp_path / "runs"
    write_run(root, "EnvA-v0", "scn-16", 1, [1.0] * 10)
    hidden = root / "EnvA-v0" / "ppo" / "mlp-64" / ".seed-1.tmp-99999"
    hidden.mkdir(parents=True)
    (hidden / "config.json").write_text("{}")
    inv = load_inventory(root)
    assert [r.policy for r in inv.runs] == ["scn-16"] and not inv.skipped


def test_es_runs_are_reported_for_the_population_and_for_the_unperturbed_policy(tmp_path):
    """An ES run gives two rows: ``es`` (the population's episodes, the paper's metric) and
    ``es-theta`` (the per-generation noise-free episode of theta; final = the summary's
    10-episode evaluation), in the training table, SCN vs MLP and the learning curves."""
    root = tmp_path / "runs"
    for policy, pop, theta, final in (("scn-16", 3.0, 10.0, 12.5), ("mlp-64", 4.0, 8.0, 7.0)):
        d = write_run(root, "EnvA-v0", policy, 1, [pop] * 40, algo="es")
        with open(d / "progress.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["generation", "timesteps", "episodes", "theta_return"])
            for g in range(1, 5):
                w.writerow([g, g * 10 * EP_LEN, g * 10, theta + g])
        summary = json.loads((d / "summary.json").read_text())
        (d / "summary.json").write_text(json.dumps({**summary, "theta_eval": {"mean": final}}))
    out = tmp_path / "out"
    text = write_report(root, out, reps=50).read_text()
    training = read_csv(out / "training.csv")
    assert float(row(training, algo="es", policy="scn-16")["final_mean"]) == 3.0
    theta = row(training, algo="es-theta", policy="scn-16")
    assert float(theta["final_mean"]) == 12.5 and float(theta["average_mean"]) == 12.5
    assert float(row(training, algo="es-theta", policy="mlp-64")["final_mean"]) == 7.0
    vs = read_csv(out / "scn_vs_mlp.csv")
    assert float(row(vs, algo="es")["final_improvement_percent"]) < 0  # SCN behind on pop
    assert float(row(vs, algo="es-theta")["final_improvement_percent"]) > 0  # ahead on theta
    assert (out / "curves_es-theta.png").is_file() and "paper-comparable" in text
    assert "Incomplete" not in text and "Failed runs" not in text


def test_reference_archive_is_shown_apart_for_the_same_cells_only(tmp_path):
    """A quick run's report shows the archived full-budget numbers of the same cells, labelled
    as not its own; cells the run did not train are left out."""
    runs, ref = tmp_path / "runs", tmp_path / "results"
    write_run(runs, "EnvA-v0", "scn-16", 1, [1.0] * 20)
    for seed in (1, 2):
        write_run(ref, "EnvA-v0", "scn-16", seed, [100.0 * seed] * 120)
        write_run(ref, "EnvB-v0", "scn-16", seed, [5.0] * 120)  # not in this run
    out = tmp_path / "out"
    text = write_report(runs, out, reps=50, reference=ref).read_text()
    assert "## 1b. Reference" in text and "Not this run's numbers" in text
    rows = read_csv(out / "reference.csv")
    assert [(r["env_id"], r["seeds"]) for r in rows] == [("EnvA-v0", "2")]
    assert float(rows[0]["final_mean"]) == 150.0
    assert float(row(read_csv(out / "training.csv"), policy="scn-16")["final_mean"]) == 1.0
    plain = write_report(runs, tmp_path / "plain", reps=50, reference=tmp_path / "none")
    assert "1b. Reference" not in plain.read_text()


def test_reference_archive_must_have_the_same_settings_and_the_best_of_several_is_picked(
        tmp_path):
    """A PPO run under baselines-2018 takes its reference from an archive of baselines-2018 runs,
    not from one of the same cells under the default protocol; of several archives the one with
    the most such cells is shown."""
    runs, later, paper = tmp_path / "runs", tmp_path / "later", tmp_path / "paper"
    _with_settings(write_run(runs, "EnvA-v0", "scn-16", 1, [1.0] * 20),
                   protocol="baselines-2018", anneal_lr=False, clip_actions=False,
                   reset_return=False)
    _with_settings(write_run(later, "EnvA-v0", "scn-16", 1, [100.0] * 120))
    _with_settings(write_run(paper, "EnvA-v0", "scn-16", 1, [300.0] * 120),
                   protocol="baselines-2018", anneal_lr=False, clip_actions=False,
                   reset_return=False)
    out = tmp_path / "out"
    text = write_report(runs, out, reps=50, reference=later).read_text()
    assert "1b. Reference" not in text  # other settings: no reference
    text = write_report(runs, out, reps=50, reference=[later, paper]).read_text()
    assert f"results archive `{paper}`" in text
    assert [float(r["final_mean"]) for r in read_csv(out / "reference.csv")] == [300.0]


def test_task_names_are_the_papers():
    from scn.envs.pybullet import PAPER_NAMES
    from scn.experiments.report.labels import task_name

    assert task_name("HopperBulletEnv-v0") == "Roboschool Hopper"
    assert task_name("scn/AtlasForwardWalkBulletEnv-v0") == "Roboschool AtlasForwardWalk"
    assert task_name("Walker2d-v5") == "Walker2d" and task_name("EnvA-v0") == "EnvA-v0"
    assert {k: task_name(k) for k in PAPER_NAMES} == PAPER_NAMES


def test_scn_vs_mlp_section_names_tasks(report):
    _, out, _, _ = report
    section = (out / "report.md").read_text().split("## 2. SCN vs MLP")[1].split("## 3.")[0]
    assert "| task | env | algo |" in section and "| EnvA-v0 | EnvA-v0 | ppo |" in section

# -- the Atari section (Table 3) ---------------------------------------------------------------
def _training(env, policy, final, average, seeds=3):
    return TrainingRow(env, "ppo", policy, seeds, 3, 0, 0, 0, "0 1 2", 1, 1, "1", final, 0.0,
                       average, 0.0, None, None)


def test_atari_table3_counts_similar_scores_as_scn_wins():
    from scn.experiments.report import atari

    rows = [
        # pong: human - random = 35.3; 5% = 1.765: -1.5 below is similar, -2 is a loss
        _training("PongNoFrameskip-v4", "cnn-scn-8", 10.0, 5.0),
        _training("PongNoFrameskip-v4", "cnn-mlp-512", 11.5, 7.0),
        _training("BreakoutNoFrameskip-v4", "cnn-scn-8", 50.0, 20.0),
        _training("BreakoutNoFrameskip-v4", "cnn-mlp-512", 40.0, 30.0),
        # no reference scores: the scale is the larger absolute score (5% of 1000 = 50)
        _training("PooyanNoFrameskip-v4", "cnn-scn-8", 960.0, 100.0),
        _training("PooyanNoFrameskip-v4", "cnn-mlp-512", 1000.0, 200.0),
        _training("AlienNoFrameskip-v4", "cnn-scn-8", 1.0, 1.0),  # no MLP-512: left out
    ]
    games = {g.game: g for g in atari.game_rows(rows)}
    assert set(games) == {"pong", "breakout", "pooyan"}
    assert (games["pong"].final_winner, games["pong"].final_by_rule) == ("scn", True)
    assert games["pong"].average_winner == "mlp"
    assert (games["breakout"].final_winner, games["breakout"].final_by_rule) == ("scn", False)
    assert games["breakout"].average_winner == "mlp"
    assert games["pooyan"].scale_from == "max |score|" and games["pooyan"].final_by_rule
    table = {t.metric: t for t in atari.table3_rows(list(games.values()))}
    assert (table["final"].scn_wins, table["final"].scn_wins_by_rule,
            table["final"].mlp_wins) == (3, 2, 0)
    assert (table["average"].scn_wins, table["average"].mlp_wins) == (0, 3)
    strict = {t.metric: t for t in atari.table3_rows(atari.game_rows(rows, tolerance=0.0))}
    assert (strict["final"].scn_wins, strict["final"].mlp_wins) == (1, 2)
    assert (table["final"].paper_scn_wins, table["final"].paper_mlp_wins) == (35, 25)


def test_an_atari_variant_is_a_game_of_its_own_scored_as_its_game():
    """The Atari family says what a game is (keyword arguments aside): a sticky-action Breakout
    gets a row of its own, labelled with its arguments, on Breakout's human - random scale."""
    from scn.experiments.report import atari

    sticky = "BreakoutNoFrameskip-v4@repeat_action_probability=0.25"
    assert atari.is_atari(sticky) and not atari.is_atari("ALE/Breakout-v5")
    rows = [_training(env, policy, final, 1.0)
            for env in ("BreakoutNoFrameskip-v4", sticky)
            for policy, final in (("cnn-scn-8", 10.0), ("cnn-mlp-512", 11.0))]
    games = {g.game: g for g in atari.game_rows(rows)}
    assert set(games) == {"breakout", "breakout@repeat_action_probability=0.25"}
    assert games["breakout@repeat_action_probability=0.25"].env_id == sticky
    assert {g.scale_from for g in games.values()} == {"human-random"}
    assert len({g.scale for g in games.values()}) == 1


def test_human_normalised_scores():
    from scn.experiments.atari_scores import REFERENCE, human_normalised

    assert human_normalised("pong", -20.7) == 0.0
    assert human_normalised("pong", 14.6) == pytest.approx(1.0)
    assert human_normalised("pooyan", 5.0) is None
    assert len(REFERENCE) == 55


def test_atari_report_section(tmp_path):
    """Two games x two policies x two seeds: Table 3, the grid, the aggregates in report.md."""

    root = tmp_path / "runs"
    for env in ("PongNoFrameskip-v4", "BreakoutNoFrameskip-v4"):
        for policy, (c, d) in (("cnn-scn-8", (-20, 5)), ("cnn-mlp-512", (-20, 0))):
            for seed in (0, 1):
                write_run(root, env, policy, seed, [c] * 50 + [d + seed] * 100)
    path = write_report(root, tmp_path / "report", reps=50)
    text = path.read_text()
    assert "## Atari (paper Table 3)" in text and "atari_curves.png" in text
    table = read_csv(tmp_path / "report" / "atari_table3.csv")
    assert {r["metric"]: r["scn_wins"] for r in table} == {"final": "2", "average": "2"}
    aggs = read_csv(tmp_path / "report" / "atari_aggregates.csv")
    assert {r["metric"] for r in aggs} >= {"IQM", "mean", "P(cnn-scn-8 > cnn-mlp-512)"}
    assert (tmp_path / "report" / "atari_curves.png").stat().st_size > 0
    with pytest.raises(ScnError, match="Atari tolerance"):
        write_report(root, tmp_path / "other", atari_tolerance=1.5)
    assert not (tmp_path / "other").exists()


def _vs_rows(root):
    """Section 2's rows and section 7's best sizes of the runs under ``root``."""
    from scn.experiments.report.aggregates import _best_labels
    from scn.experiments.report.tables import scn_vs_mlp_rows

    inv = load_inventory(root)
    vs = scn_vs_mlp_rows(training_rows(inv, {}), inv.runs)
    return vs, _best_labels(vs, "ppo", sorted({r.env_id for r in inv.runs}))


def test_best_of_family_ranges_over_sizes_not_an_ablation_mlp(tmp_path):
    """ES's ablation MLP mlp1-16 (one hidden layer) beats MLP-64 here, but Table 1's best MLP is
    a size of the sweep: mlp-64, in section 2 and in section 7's best-of-family alike."""
    from scn.experiments.report.labels import sweep_size

    for env in ("EnvA-v0", "EnvB-v0"):
        for policy, final in (("scn-16", 100.0), ("mlp-64", 80.0), ("mlp1-16", 200.0),
                              ("mlp-32x32", 300.0)):
            write_run(tmp_path, env, policy, 1, [final] * 20)
    vs, best = _vs_rows(tmp_path)
    a = next(r for r in vs if r.env_id == "EnvA-v0")
    assert (a.comparison, a.scn_policy, a.mlp_policy) == ("best, scn-16 vs mlp-64", "scn-16",
                                                          "mlp-64")
    assert best["best mlp-*"] == {"EnvA-v0": "mlp-64", "EnvB-v0": "mlp-64"}
    assert [sweep_size(p) for p in ("scn-8", "cnn-mlp-512", "mlp1-16", "scn-32x32", "linear")
            ] == [True, True, False, False, False]


def test_best_sizes_are_chosen_and_compared_on_the_seeds_every_size_ran(tmp_path):
    """A size sweep on seeds 1-2 beside SCN-16 and MLP-64 on seeds 1-4: MLP-64's seeds 3-4 (far
    ahead) would make it the best MLP on its own seeds, but over seeds 1-2 MLP-32 is; the best
    pair is compared on seeds 1-2, the same-size pair on all four."""
    for env in ("EnvA-v0", "EnvB-v0"):
        for seed, (scn16, mlp64) in enumerate(((100, 50), (100, 50), (100, 900), (100, 900)), 1):
            write_run(tmp_path, env, "scn-16", seed, [scn16] * 20)
            write_run(tmp_path, env, "mlp-64", seed, [mlp64] * 20)
        for seed in (1, 2):
            write_run(tmp_path, env, "scn-32", seed, [90.0] * 20)
            write_run(tmp_path, env, "mlp-32", seed, [60.0 * seed] * 20)
    vs, best = _vs_rows(tmp_path)
    a = {r.comparison: r for r in vs if r.env_id == "EnvA-v0"}
    assert (a["best"].scn_policy, a["best"].mlp_policy, a["best"].seed_ids) == (
        "scn-16", "mlp-32", "1 2")
    assert (a["best"].final_scn, a["best"].final_mlp) == (100.0, 90.0)  # mlp-32: (60 + 120) / 2
    same = a["scn-16 vs mlp-64"]
    assert (same.seeds, same.final_mlp) == (4, 475.0)
    assert best == {"best scn-*": {"EnvA-v0": "scn-16", "EnvB-v0": "scn-16"},
                    "best mlp-*": {"EnvA-v0": "mlp-32", "EnvB-v0": "mlp-32"}}


def test_aggregate_bounds_are_the_pairs_so_an_ablation_cannot_rescale_them(tmp_path):
    """Section 7 normalises by SCN-16 and MLP-64's runs where both ran on every env: adding a
    Linear policy on both envs (far below and far above them) leaves their IQMs as they were and
    places Linear outside [0, 1]; without MLP-64 the bounds fall back to every aggregated policy."""
    from scn.experiments.report import aggregate_rows

    def iqms(root):
        inv = load_inventory(root)
        rows = aggregate_rows(inv, training_rows(inv, {}), reps=200, seed=0)
        return ({r.policy: r.estimate for r in rows if r.metric == "IQM"},
                {r.normalisation for r in rows})

    finals = {("EnvA-v0", "scn-16"): (300, 500), ("EnvA-v0", "mlp-64"): (200, 200),
              ("EnvB-v0", "scn-16"): (90, 110), ("EnvB-v0", "mlp-64"): (100, 140)}
    for (env, policy), per_seed in finals.items():
        for seed, final in enumerate(per_seed, start=1):
            write_run(tmp_path, env, policy, seed, [final] * 100)
    before, norms = iqms(tmp_path)
    assert norms == {"per-env min-max over the runs of scn-16 and mlp-64"}
    # EnvA 200..500: scn 1/3, 1; EnvB 90..140: scn 0, 0.4; IQM of four = mean of the middle two
    assert before["scn-16"] == pytest.approx((1 / 3 + 0.4) / 2)
    for env, per_seed in (("EnvA-v0", (-1000, 5000)), ("EnvB-v0", (-1000, 5000))):
        for seed, final in enumerate(per_seed, start=1):
            write_run(tmp_path, env, "linear", seed, [final] * 100)
    after, _ = iqms(tmp_path)
    assert after["scn-16"] == before["scn-16"] and after["mlp-64"] == before["mlp-64"]
    assert after["linear"] > 1.0  # 5000 is far above the pair's max; IQM of (-4, 16, -22, 98)
    for seed in (1, 2):  # no MLP-64: bounds over every aggregated policy (scn, mlp-32, linear)
        for env in ("EnvA-v0", "EnvB-v0"):
            (tmp_path / run_path(env, "mlp-64", seed) / "summary.json").unlink()
        write_run(tmp_path, "EnvA-v0", "mlp-32", seed, [0] * 100)
        write_run(tmp_path, "EnvB-v0", "mlp-32", seed, [0] * 100)
    fallback, norms = iqms(tmp_path)
    assert norms == {"per-env min-max over the aggregated policies' runs"}
    assert 0.0 <= fallback["linear"] <= 1.0


def _with_settings(d, *, drop=(), backend=None, commit="a" * 40, **changes):
    """Give a hand-made run PPO's full default settings, changed / without the keys given."""
    from scn.trainers.base import config_record
    from scn.trainers.ppo import PPOConfig

    cfg = json.loads((d / "config.json").read_text())
    block = {k: v for k, v in config_record(PPOConfig()).items() if k not in drop}
    cfg.update(ppo={**block, **changes}, git_commit=commit)
    if backend:
        cfg["backend"] = backend
    (d / "config.json").write_text(json.dumps(cfg))


def test_settings_section_names_what_differs_from_the_defaults_and_the_code(tmp_path):
    """Cells run with non-default settings are listed with them; a cell pooling runs of different
    settings is marked and noted in section 8; a setting an older config predates is its
    default; the commits are counted; settings.csv has every cell."""
    root = tmp_path / "runs"
    for seed in (1, 2):  # seed 2's config is older than anneal_clip: it ran with its default
        _with_settings(write_run(root, "EnvA-v0", "scn-16", seed, [1.0] * 20),
                       drop=("anneal_clip",) * (seed == 2))
        _with_settings(write_run(root, "EnvA-v0", "mlp-64", seed, [1.0] * 20),
                       obs_min_var=0.01, commit="b" * 40)
    _with_settings(write_run(root, "EnvB-v0", "scn-16", 1, [1.0] * 20), clip_coef=0.1)
    _with_settings(write_run(root, "EnvB-v0", "scn-16", 2, [1.0] * 20), drop=("obs_min_var",))
    _with_settings(write_run(root, "EnvB-v0", "mlp-64", 1, [1.0] * 20), backend="jax")
    out = tmp_path / "out"
    text = write_report(root, out, reps=50).read_text()
    settings = text[text.index("### Settings and code"):text.index("## 2.")]
    assert "| EnvA-v0 | ppo | mlp-64 | 1 2 | obs_min_var=0.01 |" in settings
    assert "| EnvB-v0 | ppo | scn-16 | 1 † | clip_coef=0.1 |" in settings
    assert "| EnvB-v0 | ppo | scn-16 | 2 † | the defaults |" in settings
    assert "| EnvB-v0 | ppo | mlp-64 | 1 | backend=jax |" in settings
    assert "EnvA-v0 | ppo | scn-16" not in settings  # the defaults, not listed
    assert "Code (`config.json`'s `git_commit`): aaaaaaa (5 runs), bbbbbbb (2 runs)." in settings
    problems = text[text.index("## 8."):]
    assert ("EnvB-v0 ppo scn-16 pools runs trained with different settings: seed 2: the "
            "defaults; seed 1: clip_coef=0.1") in problems
    rows = read_csv(out / "settings.csv")
    defaults = row(rows, env_id="EnvA-v0", policy="scn-16")
    assert len(rows) == 5 and defaults["settings"] == "" and defaults["mixed"] == "false"
    assert defaults["seeds"] == "1 2"
    assert row(rows, env_id="EnvA-v0", policy="mlp-64")["commits"] == "bbbbbbb (2)"


def test_settings_section_when_every_run_used_the_defaults(tmp_path):
    root = tmp_path / "runs"
    _with_settings(write_run(root, "EnvA-v0", "scn-16", 1, [1.0] * 20))
    write_run(root, "EnvA-v0", "mlp-64", 1, [1.0] * 20)  # a config with no ppo settings at all
    write_run(root, "EnvA-v0", "mlp-64", 2, [1.0] * 20, algo="custom")
    text = write_report(root, tmp_path / "out", reps=50).read_text()
    settings = text[text.index("### Settings and code"):text.index("## 2.")]
    assert "| EnvA-v0 | custom | mlp-64 | 2 | (no trainer of this name is registered" in settings
    assert "EnvA-v0 | ppo" not in settings and "unknown (2 runs)" in settings
    one = tmp_path / "one"
    _with_settings(write_run(one, "EnvA-v0", "scn-16", 1, [1.0] * 20))
    text = write_report(one, tmp_path / "out-one", reps=50).read_text()
    assert "Every finished run was trained with its trainer's default settings" in text
    assert "pools runs" not in text


def test_a_seed_found_in_two_directories_is_noted(tmp_path):
    """Two variants' runs directories under one root pool the same seed twice: section 8 says."""
    root = tmp_path / "runs"
    for variant in ("a", "b"):
        write_run(root / variant, "EnvA-v0", "scn-16", 1, [1.0] * 20)
    write_run(root / "a", "EnvA-v0", "scn-16", 2, [1.0] * 20)
    text = write_report(root, tmp_path / "out", reps=50).read_text()
    assert ("EnvA-v0 ppo scn-16 has finished runs of one seed in more than one directory, all "
            "pooled: seed 1 x2") in text


def test_settings_shared_by_every_run_are_one_sentence(tmp_path):
    """An experiment set's own settings (Atari's, the driving set's) apply to every cell: one
    line says them instead of a table repeating them."""
    root = tmp_path / "runs"
    for env in ("EnvA-v0", "EnvB-v0"):
        for policy in ("scn-16", "mlp-64"):
            _with_settings(write_run(root, env, policy, 1, [1.0] * 20), num_envs=8, ent_coef=0.01)
    text = write_report(root, tmp_path / "out", reps=50).read_text()
    settings = text[text.index("### Settings and code"):text.index("## 2.")]
    assert ("Every finished run was trained with these settings, which differ from the ppo "
            "defaults (`scn train --algo ALGO --help`): ent_coef=0.01, num_envs=8.") in settings
    assert "| EnvA-v0 |" not in settings
