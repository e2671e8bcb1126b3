"""An env variant (Gymnasium keyword arguments in the env id) trains beside its plain env in one
sweep, in ES worker processes too, and keeps its identity through the archive, the report and
``scn eval``."""

import csv
import json

import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("rliable")

VARIANT = "Hopper-v5@exclude_current_positions_from_observation=False"  # 12 observations, not 11
GRID = ["sweep", "--name", "variants", "--envs", "Hopper-v5",
        "Hopper-v5@exclude_current_positions_from_observation=false", "--algos", "es",
        "--policies", "scn-16", "--seeds", "1", "--budget", "600", "--es.population", "4",
        "--es.final-eval-episodes", "2", "--es.evaluator", "process", "--es.num-workers", "2",
        "--executor", "inline"]


def test_a_variant_trains_archives_reports_and_evaluates_as_its_own_env(scn_cli, tmp_path):
    runs, archive = tmp_path / "runs", tmp_path / "results"
    res = scn_cli(*GRID, "--out", str(runs), timeout=600)
    assert res.returncode == 0, res.stderr
    variant = runs / VARIANT / "es/scn-16/seed-1"
    config = json.loads((variant / "config.json").read_text())
    assert config["env_id"] == VARIANT  # the canonical spelling, whatever was typed
    plain = runs / "Hopper-v5/es/scn-16/seed-1"
    assert json.loads((plain / "summary.json").read_text())["env_id"] == "Hopper-v5"

    res = scn_cli("archive", str(runs), str(archive))
    assert res.returncode == 0 and "2 run(s) added" in res.stdout, res.stderr
    res = scn_cli(*GRID, "--out", str(tmp_path / "again"), "--archive", str(archive), timeout=600)
    assert res.returncode == 0 and res.stdout.count("(in the archive") == 2, res.stdout

    res = scn_cli("report", str(archive), "--out", str(tmp_path / "report"))
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "report/training.csv") as f:
        params = {r["env_id"]: int(r["params"]) for r in csv.DictReader(f)}
    # ES SCN-16 (one hidden layer of 16): (obs + 1) * 16 + 16 * 3 + obs * 3 + 3 for 3 actions
    assert params == {"Hopper-v5": 276, VARIANT: 295}
    assert f"| {VARIANT} | es | scn-16 |" in (tmp_path / "report/report.md").read_text()

    res = scn_cli("eval", str(variant), "--episodes", "1", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["env_id"] == VARIANT
