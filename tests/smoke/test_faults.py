"""Fault injection: a training process killed in the middle of each kind of write, then resumed
(or started again when nothing was left), ends identical to an uninterrupted run; logs damaged
after a kill resume exactly or are refused in one line; a second writer is refused.

``SCN_FAULT_KILL=NAME:N`` (``scn.fileio``) makes the process SIGKILL itself halfway through its
N-th write of the file NAME.
"""

import csv
import json
import os
import shutil
import socket
import subprocess
import sys
import time

import pytest

from scn.errors import ScnError
from scn.fileio import dump_checked
from scn.rundir import read_checkpoint
from scn.trainers import RunSpec
from scn.trainers import train as train_in_process
from scn.trainers.ppo import PPOConfig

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
        # the half-built directory, under its temporary name, and the lock file nobody holds
        stale, lock = sorted(tmp_path.iterdir())
        assert stale.name.startswith(".run.tmp-") and lock.name == "run.lock"
        res = train(scn_cli, out)
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr
    assert record(out) == reference
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # the stale build was removed
    leftovers = [p.name for d in (out, out / "checkpoints") for p in d.glob(".*")]
    assert leftovers == []


# -- damaged logs after a kill -------------------------------------------------------------------
SPEC = RunSpec("Pendulum-v1", "scn-16", 2, 2048, checkpoint_every=2)  # 8 iterations of 256 steps
CFG = PPOConfig(num_steps=256, num_minibatches=4, update_epochs=2)
SPEC_ARGS = ["train", "--env", "Pendulum-v1", "--policy", "scn-16", "--seed", "2",
             "--total-timesteps", "2048", "--checkpoint-every", "2", "--ppo.num-steps", "256",
             "--ppo.num-minibatches", "4", "--ppo.update-epochs", "2", "--no-progress"]


@pytest.fixture(scope="module")
def cut(tmp_path_factory):
    """A run stopped after iteration 7 (checkpoints at 2, 4 and 6; its logs one iteration
    further), and the uninterrupted run's record."""
    root = tmp_path_factory.mktemp("damage")
    train_in_process(SPEC, CFG, root / "full")

    def stop(info):
        if info.timesteps >= 7 * 256:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_in_process(SPEC, CFG, root / "cut", progress=stop)
    return root / "cut", record(root / "full")


def damaged(data: bytes, kind: str, counted: int) -> bytes | None:
    """``data`` (a log) damaged as ``kind`` says; ``counted``: the bytes latest.ckpt counts."""
    row = data.index(b"\n") + 1  # the first row after the header
    row_end = data.index(b"\n", row) + 1
    digit = next(i for i in range(row + 2, row_end) if data[i:i + 1].isdigit())
    edited = bytes([ord("0") + (data[digit] - ord("0") + 1) % 10])
    return {
        "deleted": None,
        "cut before the offset": data[:counted - 3],  # inside a row latest.ckpt counts
        "cut after the offset": data[:counted + 3],
        "a value edited in place": data[:digit] + edited + data[digit + 1:],
        "a torn row": data[:row + 3] + data[row_end:],
        "a garbage row": data[:row] + b"\x00\xffnot,a,row\n" + data[row:],
        "a torn row at the end": data + b"1792,-3",
    }[kind]


OUTCOME = {"deleted": "refused", "cut before the offset": "from latest-1.ckpt",
           "cut after the offset": "exact", "a value edited in place": "refused",
           "a torn row": "refused", "a garbage row": "refused", "a torn row at the end": "exact"}


def snapshot(run):
    return {p: p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def damage_copy(cut_run, tmp_path, log, kind):
    run = tmp_path / "run"
    shutil.copytree(cut_run, run)
    counted = read_checkpoint(run / "checkpoints" / "latest.ckpt")["logs"][log]
    data = damaged((run / log).read_bytes(), kind, counted)
    if data is None:
        (run / log).unlink()
    else:
        (run / log).write_bytes(data)
    return run


# progress.csv takes the same path as episodes.csv: a few of its cases in CI's second pass
SLOW_ON_PROGRESS = ("cut after the offset", "a torn row", "a garbage row", "a torn row at the end")


@pytest.mark.parametrize(("log", "kind"), [
    *(("episodes.csv", kind) for kind in OUTCOME),
    *(pytest.param("progress.csv", kind, marks=[pytest.mark.slow] * (kind in SLOW_ON_PROGRESS))
      for kind in OUTCOME)])
def test_damaged_logs_resume_exactly_or_are_refused(cut, tmp_path, capsys, log, kind):
    """Whatever happened to a log since the kill: the resumed run ends as the uninterrupted one
    (from an older checkpoint, said on stderr, when the newest's rows were damaged), or resume
    refuses in one line and changes nothing; never a traceback, never a wrong summary."""
    run = damage_copy(cut[0], tmp_path, log, kind)
    before = snapshot(run)
    capsys.readouterr()
    if OUTCOME[kind] == "refused":
        with pytest.raises(ScnError, match="no intact checkpoint matches its logs") as err:
            train_in_process(SPEC, CFG, run, resume=True)
        assert "\n" not in str(err.value) and log in str(err.value)
        assert snapshot(run) == before and not (tmp_path / "run.lock").exists()
        return
    train_in_process(SPEC, CFG, run, resume=True)
    warnings = capsys.readouterr().err.splitlines()
    if OUTCOME[kind] == "exact":
        assert warnings == []
    else:
        (warning,) = warnings
        assert "latest.ckpt does not match the logs" in warning and OUTCOME[kind] in warning
    assert record(run) == cut[1]


def test_damaged_log_is_refused_in_one_line_by_scn_train(cut, tmp_path, scn_cli):
    run = damage_copy(cut[0], tmp_path, "episodes.csv", "a garbage row")
    before = snapshot(run)
    res = scn_cli(*SPEC_ARGS, "--out", str(run), "--resume")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith(f"scn: error: cannot resume {run}: no intact checkpoint matches")
    assert snapshot(run) == before


def without_log_digests(run):
    """Rewrite the checkpoints of ``run`` as scn wrote them before the logs' digests."""
    for path in (run / "checkpoints").glob("*.ckpt"):
        doc = read_checkpoint(path)
        del doc["log_sha256"]
        path.write_bytes(dump_checked({**doc, "version": 1}))


@pytest.mark.parametrize(("kind", "resumes"), [("cut after the offset", True),
                                               ("a garbage row", False)])
def test_checkpoints_without_log_digests_still_resume(cut, tmp_path, kind, resumes):
    run = damage_copy(cut[0], tmp_path, "episodes.csv", kind)
    without_log_digests(run)
    if resumes:
        train_in_process(SPEC, CFG, run, resume=True)
        assert record(run) == cut[1]
    else:
        with pytest.raises(ScnError, match=r"matches its logs.*episodes\.csv ends inside a row"):
            train_in_process(SPEC, CFG, run, resume=True)


def test_no_checkpoint_left_restarts_the_run_and_says_so(cut, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(cut[0], run)
    shutil.rmtree(run / "checkpoints")
    (run / "checkpoints").mkdir()
    capsys.readouterr()
    train_in_process(SPEC, CFG, run, resume=True)
    (warning,) = capsys.readouterr().err.splitlines()
    assert warning == (f"scn: warning: {run} has no checkpoint (they were deleted, or it was "
                       "stopped before its first): training it from the start, without the 7 "
                       "iteration(s) in its progress.csv")
    assert record(run) == cut[1]


# -- two writers ---------------------------------------------------------------------------------
def logged_iterations(run) -> int:
    """The rows of progress.csv, once checked to be iterations 1, 2, ... once each."""
    if not (run / "progress.csv").exists():
        return 0
    with open(run / "progress.csv", newline="") as f:
        rows = [r for r in csv.reader(f)][1:]
    complete = [r for r in rows if len(r) == len(rows[0])] if rows else []
    assert [int(r[0]) for r in complete] == list(range(1, len(complete) + 1))
    return len(complete)


def wait_for(condition, timeout: float) -> None:
    deadline = time.time() + timeout
    while not condition():
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)


def test_a_second_scn_train_on_a_run_is_refused_naming_the_first(tmp_path, scn_cli):
    out = tmp_path / "run"
    long = [*ARGS, "--out", str(out)]
    long[long.index("--total-timesteps") + 1] = "1000000"
    first = subprocess.Popen([sys.executable, "-m", "scn.cli", *long],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: logged_iterations(out) >= 2, 240)
        second = scn_cli(*long, "--resume")
        at = logged_iterations(out)
        wait_for(lambda: logged_iterations(out) > at, 60)  # the first goes on training
    finally:
        first.kill()
        first.wait()
    assert second.returncode == 2 and "Traceback" not in second.stderr
    (line,) = second.stderr.strip().splitlines()
    assert line.startswith(f"scn: error: {out} is being written by pid {first.pid} on "
                           f"{socket.gethostname()} since 20")
    assert logged_iterations(out) >= at  # one writer's rows, each once
