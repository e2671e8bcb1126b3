"""Fault injection: a training process killed in the middle of each kind of write, then resumed
(or started again when nothing was left), ends identical to an uninterrupted run.

``SCN_FAULT_KILL=NAME:N`` (``scn.fileio``) makes the process SIGKILL itself halfway through its
N-th write of the file NAME.
"""

import csv
import json
import os

import pytest

ARGS = ["train", "--env", "Pendulum-v1", "--policy", "scn-16", "--seed", "2",
        "--total-timesteps", "1024", "--checkpoint-every", "1", "--ppo.num-steps", "256",
        "--ppo.num-minibatches", "4", "--ppo.update-epochs", "2", "--no-progress"]
TIMING = ("wall_time_s", "steps_per_second")


def train(scn_cli, out, *extra, fault=None):
    env = {**os.environ, "SCN_FAULT_KILL": fault} if fault else None
    return scn_cli(*ARGS, "--out", str(out), *extra, env=env)


def record(out):
    """What must not depend on the kill: episodes, policy bytes, progress and summary."""
    with open(out / "progress.csv", newline="") as f:
        progress = [{k: v for k, v in r.items() if k not in ("sps", "wall_s")}
                    for r in csv.DictReader(f)]
    summary = json.loads((out / "summary.json").read_text())
    return {"episodes": (out / "episodes.csv").read_bytes(),
            "policy": (out / "policy.scn").read_bytes(), "progress": progress,
            "summary": {k: v for k, v in summary.items() if k not in TIMING}}


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scn_cli):
    out = tmp_path_factory.mktemp("faults") / "run"
    res = train(scn_cli, out)
    assert res.returncode == 0, res.stderr
    return record(out)


@pytest.mark.parametrize("fault", [
    "config.json:1",  # nothing is left: started again
    "episodes.csv:3",  # a torn CSV row after the first checkpoint
    "latest.ckpt:3",  # latest.ckpt renamed to latest-1.ckpt, the new one half written
    # the other files' writes, in CI's second pass (pyproject.toml)
    *(pytest.param(f, marks=pytest.mark.slow) for f in ("final.ckpt:1", "policy.scn:1",
                                                        "summary.json:1")),
])
def test_killed_at_a_write_then_resumed_is_identical(reference, tmp_path, scn_cli, fault):
    out = tmp_path / "run"
    killed = train(scn_cli, out, fault=fault)
    assert killed.returncode == -9, f"{fault} was not reached: {killed.stderr}"
    assert not (out / "summary.json").exists()
    if out.exists():
        res = train(scn_cli, out, "--resume")
    else:
        (stale,) = tmp_path.iterdir()  # the half-built directory, under its temporary name
        assert stale.name.startswith(".run.tmp-")
        res = train(scn_cli, out)
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr
    assert record(out) == reference
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # the stale build was removed
    leftovers = [p.name for d in (out, out / "checkpoints") for p in d.glob(".*")]
    assert leftovers == []
