"""The results archive: compact, read by the report exactly as the runs it came from, skipped by
a sweep pointed at it, idempotent, and never overwriting a different run."""

import gzip
import json
import shutil

import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("rliable")

# learned-structure at a toy budget: PPO and ES runs (ES gives the es-theta view) and every kind
# of evaluation (module views, pseudo-SCN)
GRID = ["--envs", "Pendulum-v1", "--seeds", "1", "--budget", "512", "--algos", "ppo,es",
        "--ppo.num-steps", "256", "--ppo.num-minibatches", "4", "--ppo.update-epochs", "1",
        "--es.population", "2", "--es.final-eval-episodes", "2", "--executor", "inline"]


@pytest.fixture(scope="module")
def archived(tmp_path_factory, scn_cli):
    root = tmp_path_factory.mktemp("archive")
    runs, dest = root / "runs", root / "results"
    res = scn_cli("experiment", "run", "learned-structure", *GRID, "--out", str(runs),
                  "--no-report", timeout=600)
    assert res.returncode == 0, res.stderr
    res = scn_cli("archive", str(runs), str(dest))
    assert res.returncode == 0, res.stderr
    assert "6 run(s) added" in res.stdout
    return runs, dest


def test_archive_holds_compact_runs_and_no_checkpoints(archived):
    runs, dest = archived
    run = dest / "Pendulum-v1/es/mlp1-16/seed-1"
    assert sorted(p.name for p in run.iterdir()) == [
        "config.json", "episodes.csv.gz", "policy.scn", "progress.csv.gz", "summary.json"]
    src = runs / "Pendulum-v1/es/mlp1-16/seed-1"
    assert gzip.decompress((run / "episodes.csv.gz").read_bytes()) == \
        (src / "episodes.csv").read_bytes()
    assert (dest / "sweep.json").is_file() and any((dest / "evals").rglob("*.json"))


def test_report_of_the_archive_equals_report_of_the_runs(archived, scn_cli, tmp_path):
    runs, dest = archived
    for d, out in ((runs, tmp_path / "a"), (dest, tmp_path / "b")):
        assert scn_cli("report", str(d), "--out", str(out)).returncode == 0
    a, b = tmp_path / "a", tmp_path / "b"
    names = sorted(p.name for p in a.iterdir() if p.suffix == ".csv")
    assert names == sorted(p.name for p in b.iterdir() if p.suffix == ".csv")
    assert "training.csv" in names and "learned_structure.csv" in names
    for name in names:
        assert (a / name).read_text() == (b / name).read_text(), name
    text = lambda p: "\n".join(p.read_text().splitlines()[3:])  # noqa: E731 (after the dir line)
    assert text(a / "report.md") == text(b / "report.md")
    assert "es-theta" in (a / "training.csv").read_text()


def test_sweep_pointed_at_the_archive_trains_nothing(archived, scn_cli, tmp_path):
    _, dest = archived
    res = scn_cli("experiment", "run", "learned-structure", *GRID, "--out", str(tmp_path / "new"),
                  "--archive", str(dest), "--no-report", timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("(in the archive") == 6
    assert not list((tmp_path / "new").rglob("config.json"))  # nothing trained
    assert not list((tmp_path / "new" / "evals").rglob("*.json"))  # nor evaluated


def test_archiving_again_is_a_no_op_and_a_different_run_is_refused(archived, scn_cli, tmp_path):
    runs, dest = archived
    copy = tmp_path / "results"
    shutil.copytree(dest, copy)
    res = scn_cli("archive", str(runs), str(copy))
    assert res.returncode == 0 and "0 run(s) added, 6 already there" in res.stdout
    summary = runs / "Pendulum-v1/ppo/linear/seed-1/summary.json"
    doc = json.loads(summary.read_text())
    other = tmp_path / "other"
    shutil.copytree(runs, other)
    (other / "Pendulum-v1/ppo/linear/seed-1/summary.json").write_text(
        json.dumps({**doc, "final_reward": 0.0}))
    before = sorted(p.as_posix() for p in copy.rglob("*"))
    res = scn_cli("archive", str(other), str(copy))
    assert res.returncode == 2 and "already archived with other contents" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert sorted(p.as_posix() for p in copy.rglob("*")) == before


def test_bad_archive_input(scn_cli, tmp_path):
    res = scn_cli("archive", str(tmp_path / "nowhere"), str(tmp_path / "dest"))
    assert res.returncode == 2 and "does not exist" in res.stderr
    res = scn_cli("sweep", "--envs", "Pendulum-v1", "--archive", str(tmp_path / "nowhere"),
                  "--out", str(tmp_path / "runs"))
    assert res.returncode == 2 and "is not a directory" in res.stderr
    assert not (tmp_path / "dest").exists() and not (tmp_path / "runs").exists()
