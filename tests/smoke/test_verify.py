"""``scn verify``: a tiny run replays identically on the machine that trained it; a planted
difference in its logs or its state is reported where it is; a changed recorded MuJoCo version
(edited in config.json: no second MuJoCo is installed) is reported as an environment
difference; bad input exits 2 and nothing is ever written into the run directory."""

from __future__ import annotations

import csv
import gzip
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from scn.cli import main
from scn.errors import ScnError
from scn.fileio import dump_checked
from scn.rundir import read_checkpoint
from scn.trainers import RunSpec, train
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig
from scn.verify import verify

PPO_RUN = RunSpec("Hopper-v5", "scn-16", 3, 1024, checkpoint_every=1)  # 4 iterations
PPO = PPOConfig(num_steps=256, num_minibatches=4, update_epochs=2)
ES_RUN = RunSpec("Hopper-v5", "scn-16", 2, 1200, checkpoint_every=1)
ES = ESConfig(population=4, final_eval_episodes=1)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ppo") / "run"
    train(PPO_RUN, PPO, out)
    return out


@pytest.fixture(scope="module")
def es_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("es") / "run"
    train(ES_RUN, ES, out)
    return out


def snapshot(path: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(path)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(path.rglob("*"))}


def scn_verify(*args: str) -> int:
    """``scn verify ARGS``' exit code (0 when it returns)."""
    try:
        main(["verify", *map(str, args)])
    except SystemExit as e:
        return int(e.code)
    return 0


def copy_run(run: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "copy"
    shutil.copytree(run, dest)
    return dest


def edit_csv(path: Path, row: int, column: str, value: str) -> None:
    """Set ``column`` of data row ``row`` (1-based) of a CSV log."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    rows[row - 1][column] = value
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_ppo_run_verifies_identically_and_is_left_untouched(ppo_run, capsys):
    before = snapshot(ppo_run)
    assert scn_verify(ppo_run) == 0
    out = capsys.readouterr().out
    assert "replayed the first 3 of its 4 iterations" in out
    assert "same: progress.csv rows 1-3: identical" in out
    assert "same: checkpoint at iteration 3: identical" in out
    assert "recorded environment: the same as this one" in out
    assert out.rstrip().endswith("identical")
    assert snapshot(ppo_run) == before


def test_whole_replay_compares_the_policy_and_summary(ppo_run):
    result = verify(ppo_run, all_iterations=True)
    assert result.identical and result.iterations == 4
    said = [c.what for c in result.comparisons]
    assert "policy.scn: identical" in said
    assert any(s.startswith("summary.json: identical") for s in said)


def test_planted_return_is_reported_with_its_row(ppo_run, tmp_path, capsys):
    run = copy_run(ppo_run, tmp_path)
    edit_csv(run / "episodes.csv", 5, "return", "1.25")
    assert scn_verify(run) == 1
    out = capsys.readouterr().out
    assert "DIFFERS: episodes.csv first differs at row 5 (the episode that ended at step " in out
    assert "return 1.25 recorded, " in out and out.rstrip().endswith("differs")


def test_planted_progress_value_is_reported_with_its_iteration(ppo_run, tmp_path):
    run = copy_run(ppo_run, tmp_path)
    edit_csv(run / "progress.csv", 2, "approx_kl", "0.5")
    (differs,) = verify(run).differences
    assert differs.startswith("progress.csv first differs at row 2 (iteration 2): approx_kl 0.5 "
                              "recorded, ")


def first_array(tree: dict) -> tuple[list[str], np.ndarray]:
    """``(keys, array)`` of the first float array in a decoded checkpoint state."""
    for k, v in tree.items():
        if isinstance(v, dict) and (found := first_array(v)):
            return [k, *found[0]], found[1]
        if isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.size:
            return [k], v
    return None


def test_planted_parameter_is_reported_with_its_entry(ppo_run, tmp_path):
    run = copy_run(ppo_run, tmp_path)
    ckpt = run / "checkpoints" / "latest-1.ckpt"  # iteration 3 of 4
    doc = read_checkpoint(ckpt)
    assert doc["state"]["iteration"] == 3
    keys, array = first_array(doc["state"]["ppo"])
    planted = array.copy()
    planted.flat[0] += 1.0
    parent = doc["state"]["ppo"]
    for k in keys[:-1]:
        parent = parent[k]
    parent[keys[-1]] = planted
    ckpt.write_bytes(dump_checked({k: v for k, v in doc.items() if k != "sha256"}))
    (differs,) = verify(run).differences
    where = ".".join(["state", "ppo", *keys])
    assert differs.startswith(f"checkpoint at iteration 3 first differs at {where}: 1 of "
                              f"{array.size} elements differ, the first at ")


def test_recorded_mujoco_version_is_an_environment_difference(ppo_run, tmp_path, capsys):
    run = copy_run(ppo_run, tmp_path)
    cfg = json.loads((run / "config.json").read_text())
    now = cfg["environment"]["mujoco"]
    cfg["environment"]["mujoco"] = "4.2.0" if now != "4.2.0" else "4.0.1"
    (run / "config.json").write_text(json.dumps(cfg))
    assert scn_verify(run, "--iterations", "2") == 0  # the numbers agree: exit 0, but said
    out = capsys.readouterr().out
    assert f"recorded environment differs from this one: mujoco {cfg['environment']['mujoco']} " \
        f"there, {now} now" in out


def test_archived_run_compares_the_logs_and_says_the_state_was_not(ppo_run, tmp_path):
    """An archived run (scn archive): gzipped logs, no checkpoints."""
    run = copy_run(ppo_run, tmp_path)
    shutil.rmtree(run / "checkpoints")
    for name in ("episodes.csv", "progress.csv"):
        (run / f"{name}.gz").write_bytes(gzip.compress((run / name).read_bytes()))
        (run / name).unlink()
    result = verify(run, iterations=2)
    assert result.identical
    (skipped,) = [c.what for c in result.comparisons if c.status == "not compared"]
    assert skipped.startswith("parameters: the run kept no checkpoint at iteration 2")


def test_es_run_verifies_identically(es_run):
    assert verify(es_run, iterations=2).identical
    result = verify(es_run, all_iterations=True)
    assert result.identical, result.comparisons
    said = " ".join(c.what for c in result.comparisons)
    assert f"checkpoint at generation {result.iterations}: identical" in said
    assert "policy.scn: identical" in said and "summary.json: identical" in said
    edit_csv(es_run / "episodes.csv", 1, "length", "7")
    try:
        (differs,) = verify(es_run, iterations=2).differences
    finally:
        shutil.rmtree(es_run)  # the fixture's run is spoilt
    assert differs.startswith("episodes.csv first differs at row 1 ") and "length 7" in differs


@pytest.mark.parametrize(("change", "message"), [
    (lambda d: (d / "config.json").unlink(), "is not a run directory"),
    (lambda d: (d / "progress.csv").write_text(""), "has logged no iteration yet"),
    (lambda d: _set_config(d, lambda c: c["ppo"].update(no_such_setting=1)),
     "settings this version of scn does not have (no_such_setting)"),
    (lambda d: _set_config(d, lambda c: c.update(algo="nope")), "unknown algo 'nope'"),
    (lambda d: _set_config(d, lambda c: c.update(seed=-1)), "seed must be non-negative"),
])
def test_bad_input_exits_2_before_replaying(ppo_run, tmp_path, capsys, change, message):
    run = copy_run(ppo_run, tmp_path)
    change(run)
    with pytest.raises(ScnError, match=re.escape(message)):
        verify(run)
    assert scn_verify(run) == 2
    assert message.split("(")[0] in capsys.readouterr().err
    assert scn_verify(ppo_run, "--iterations", "0") == 2


def _set_config(run: Path, edit) -> None:
    cfg = json.loads((run / "config.json").read_text())
    edit(cfg)
    (run / "config.json").write_text(json.dumps(cfg))


def test_eval_shows_where_the_run_was_trained(ppo_run, capsys):
    main(["eval", str(ppo_run), "--episodes", "1"])
    out = capsys.readouterr().out
    assert "trained in: python " in out and "mujoco " in out
    assert "evaluated in another environment" not in out
    main(["eval", str(ppo_run), "--episodes", "1", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert doc["trained_in"] == doc["environment_now"] and doc["environment_differs"] == []


@pytest.mark.slow
def test_acktr_run_verifies_identically(tmp_path):
    from scn.trainers.acktr import ACKTRConfig

    out = tmp_path / "run"
    train(RunSpec("Pendulum-v1", "scn-16", 1, 600, checkpoint_every=1),
          ACKTRConfig(batch_steps=200, vf_iters=2), out)
    result = verify(out, iterations=2)
    assert result.identical, result.comparisons
    assert "checkpoint at iteration 2: identical" in " ".join(c.what for c in result.comparisons)
