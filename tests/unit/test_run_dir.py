"""The run directory: its logs (CSVs, TensorBoard read back as TensorBoard would), checksummed
and rotated checkpoints, and its creation under a temporary name."""

from __future__ import annotations

import csv
import os
import struct
import subprocess
import sys

import numpy as np
import pytest
from flax import serialization
from tensorboardX.proto import event_pb2

from scn.errors import ScnError
from scn.rundir import EventLog, RunDir, read_checkpoint


def read_events(path) -> list[event_pb2.Event]:
    """Parse a TFRecord file of ``Event`` protos (length, crc, payload, crc per record)."""
    data, events, pos = path.read_bytes(), [], 0
    while pos < len(data):
        (length,) = struct.unpack("<Q", data[pos:pos + 8])
        events.append(event_pb2.Event.FromString(data[pos + 12:pos + 12 + length]))
        pos += 12 + length + 4
    return events


def scalars(path) -> list[tuple[int, dict[str, float]]]:
    return [(e.step, {v.tag: v.simple_value for v in e.summary.value})
            for e in read_events(path) if e.summary.value]


def test_event_log_writes_one_event_per_call(tmp_path):
    log = EventLog(tmp_path)
    log.scalars({"losses/loss": 1.5, "charts/SPS": 1000}, 64)
    log.scalars({"losses/loss": 0.5}, 128)
    log.close()
    (path,) = tmp_path.glob("events.out.tfevents.*")
    assert read_events(path)[0].file_version == "brain.Event:2"
    assert scalars(path) == [(64, {"losses/loss": 1.5, "charts/SPS": 1000.0}),
                             (128, {"losses/loss": 0.5})]


def test_resumed_log_purges_and_keeps_the_first_file(tmp_path):
    first = EventLog(tmp_path)
    first.scalars({"x": 1.0}, 10)
    first.close()
    second = EventLog(tmp_path, purge_step=10)  # same second: gets its own file
    second.scalars({"x": 2.0}, 10)
    second.close()
    files = list(tmp_path.glob("events.out.tfevents.*"))
    starts = {f: [(e.step, e.session_log.status) for e in read_events(f)
                  if e.HasField("session_log")] for f in files}
    (old,) = (f for f in files if not starts[f])
    (new,) = (f for f in files if starts[f] == [(10, event_pb2.SessionLog.START)])
    assert scalars(old) == [(10, {"x": 1.0})] and scalars(new) == [(10, {"x": 2.0})]


def test_episodes_go_to_csv_each_and_to_tensorboard_as_a_mean(tmp_path):
    run = RunDir(tmp_path / "run", {"algo": "test"})
    run.open_logs(None)
    run.log_episodes([(100, 10.0, 50), (180, -4.0, 30)])
    run.log_episodes([])
    run.log_progress({"iteration": 1}, {"losses/loss": 0.25}, 200)
    run.close()
    with open(tmp_path / "run" / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(int(r["timesteps"]), float(r["return"]), int(r["length"])) for r in rows] == [
        (100, 10.0, 50), (180, -4.0, 30)]
    assert run.episode_returns == [10.0, -4.0]
    (path,) = (tmp_path / "run").glob("events.out.tfevents.*")
    (ep_step, ep), (step, losses) = scalars(path)
    assert ep_step == 180 and ep == pytest.approx({"charts/episodic_return": 3.0,
                                                   "charts/episodic_length": 40.0})
    assert (step, losses) == (200, {"losses/loss": 0.25})


def test_run_path_and_readers(tmp_path):
    from scn.rundir import (
        last_progress_timesteps,
        read_config,
        read_episodes,
        read_summary,
        run_path,
    )

    assert run_path("ALE/Pong-v5", "ppo", "cnn-scn-8", 2) == "ALE_Pong-v5/ppo/cnn-scn-8/seed-2"
    with pytest.raises(ScnError, match="not a run directory"):
        read_config(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ScnError, match="corrupt"):
        read_config(tmp_path)
    assert read_summary(tmp_path) is None and last_progress_timesteps(tmp_path) is None
    (tmp_path / "episodes.csv").write_text("timesteps,return,length\n10,1.5,10\n20,2.5,10\n3")
    with pytest.raises(ValueError, match="line 4"):
        read_episodes(tmp_path)
    steps, returns = read_episodes(tmp_path, tolerate_torn_tail=True)
    assert steps.tolist() == [10, 20] and returns.tolist() == [1.5, 2.5]
    (tmp_path / "progress.csv").write_text("iteration,timesteps\n1,2048\n2,40")
    assert last_progress_timesteps(tmp_path) == 40


def test_log_rows_read_a_plain_or_an_archived_log(tmp_path):
    import gzip

    from scn.rundir import read_log_rows

    assert read_log_rows(tmp_path, "episodes.csv") == []
    text = "timesteps,return,length\n10,1.5,10\n30,2.5,20\n"
    (tmp_path / "episodes.csv.gz").write_bytes(gzip.compress(text.encode()))
    rows = read_log_rows(tmp_path, "episodes.csv")
    assert [r["length"] for r in rows] == ["10", "20"]
    (tmp_path / "episodes.csv").write_text(text.replace("20\n", "25\n"))  # the plain log wins
    assert read_log_rows(tmp_path, "episodes.csv")[-1]["length"] == "25"


def test_summary_record_round_trip():
    from scn.trainers import Summary

    doc = {"algo": "es", "env_id": "Hopper-v5", "policy": "scn-16", "seed": 1, "timesteps": 9,
           "episodes": 2, "average_episodic_reward": 1.0, "final_reward": 2.0,
           "wall_time_s": 0.5, "steps_per_second": 18.0, "status": "finished",
           "generations": 3}
    s = Summary.from_json(doc)
    assert s.extra == {"generations": 3} and s.final_reward == 2.0
    with pytest.raises(ScnError, match="lacks final_reward"):
        Summary.from_json({k: v for k, v in doc.items() if k != "final_reward"})


@pytest.mark.parametrize(("kwargs", "fragment"), [
    ({"total_timesteps": 0}, "total_timesteps must be positive"),
    ({"seed": -1}, "seed must be non-negative"),
    ({"checkpoint_every": 0}, "checkpoint_every must be at least 1"),
    ({"backend": "gpu"}, "unknown backend 'gpu'"),
])
def test_run_spec_validates_on_construction(kwargs, fragment):
    from scn.trainers import RunSpec

    args = {"env_id": "Hopper-v5", "policy": "scn-16", "seed": 1, "total_timesteps": 10,
            **kwargs}
    with pytest.raises(ScnError, match=fragment):
        RunSpec(**args)


# -- checkpoints and creation ------------------------------------------------------------------
def flip(path, n=40):
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + n] = bytes(b ^ 0xFF for b in data[mid:mid + n])
    path.write_bytes(bytes(data))


def checkpointed_run(path, saves=4, final=True):
    run = RunDir(path, {"algo": "test"})
    run.open_logs(None)
    for i in range(1, saves + 1):
        run.log_progress({"iteration": i}, {}, i)
        state = {"iteration": i, "w": np.full(64, float(i))}
        run.save_checkpoint(state, 10 * i, final and i == saves)
    run.close()
    return path / "checkpoints"


def test_checkpoints_rotate_and_resume_takes_the_newest_intact_one(tmp_path, capsys):
    ckpts = checkpointed_run(tmp_path / "run")
    assert sorted(p.name for p in ckpts.iterdir()) == [
        "final.ckpt", "latest-1.ckpt", "latest-2.ckpt", "latest.ckpt"]
    assert [read_checkpoint(ckpts / n)["timesteps"]
            for n in ("latest.ckpt", "latest-1.ckpt", "latest-2.ckpt")] == [40, 30, 20]
    run = RunDir(tmp_path / "run", {"algo": "test"}, resume=True)
    assert run.load_checkpoint()["timesteps"] == 40 and capsys.readouterr().err == ""
    for name in ("latest.ckpt", "final.ckpt"):
        flip(ckpts / name)
        with pytest.raises(ScnError, match=f"{name} is corrupt or truncated.*sha256"):
            read_checkpoint(ckpts / name)
    doc = run.load_checkpoint()
    assert doc["timesteps"] == 30 and doc["state"]["iteration"] == 3
    warnings = capsys.readouterr().err.splitlines()
    assert len(warnings) == 2 and all("from latest-1.ckpt (timesteps 30)" in w for w in warnings)
    run.open_logs(doc)  # the CSV is cut back to that checkpoint
    run.close()
    assert len((tmp_path / "run" / "progress.csv").read_text().splitlines()) == 1 + 3


def test_no_intact_checkpoint_is_refused_and_changes_nothing(tmp_path):
    ckpts = checkpointed_run(tmp_path / "run", saves=2, final=False)
    (ckpts / "latest.ckpt").write_bytes(b"\x00garbage")
    flip(ckpts / "latest-1.ckpt")
    before = {p: p.read_bytes() for p in (tmp_path / "run").rglob("*") if p.is_file()}
    with pytest.raises(ScnError, match="no intact checkpoint") as err:
        RunDir(tmp_path / "run", {"algo": "test"}, resume=True).load_checkpoint()
    message = str(err.value)
    assert "\n" not in message and "latest.ckpt" in message and "latest-1.ckpt" in message
    assert {p: p.read_bytes() for p in (tmp_path / "run").rglob("*") if p.is_file()} == before


def test_checkpoint_without_checksum_loads_unverified(tmp_path):
    """Checkpoints written before checksums: accepted; unknown entries without one: refused."""
    ckpts = checkpointed_run(tmp_path / "run", saves=1)
    doc = {"format": "scn-checkpoint", "version": 1, "timesteps": 7, "logs": {},
           "state": {"iteration": 1, "w": np.arange(3.0)}}
    (ckpts / "latest.ckpt").write_bytes(serialization.msgpack_serialize(doc))
    assert read_checkpoint(ckpts / "latest.ckpt")["timesteps"] == 7
    (ckpts / "latest.ckpt").write_bytes(serialization.msgpack_serialize({**doc, "sha2f6": "x"}))
    with pytest.raises(ScnError, match="no checksum and unknown entries sha2f6"):
        read_checkpoint(ckpts / "latest.ckpt")


def test_run_directory_is_built_aside_and_renamed_into_place(tmp_path, monkeypatch):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".run.tmp-{dead.pid}"
    (stale / "checkpoints").mkdir(parents=True)
    alive = tmp_path / f".run.tmp-{os.getppid()}"  # another live process's build: kept
    alive.mkdir()
    (tmp_path / "run").mkdir()  # an empty directory at the target is replaced
    RunDir(tmp_path / "run", {"algo": "test"}).close()
    assert sorted(p.name for p in tmp_path.iterdir()) == [alive.name, "run"]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["checkpoints", "config.json"]
    with pytest.raises(ScnError, match="already exists; resume it"):
        RunDir(tmp_path / "run", {"algo": "test"})

    # killed while writing config.json: the target does not exist (no half-made directory)
    def killed(path, data):
        raise KeyboardInterrupt

    monkeypatch.setattr("scn.rundir.atomic_write", killed)
    with pytest.raises(KeyboardInterrupt):
        RunDir(tmp_path / "other", {"algo": "test"})
    assert not (tmp_path / "other").exists()


# -- one writer at a time --------------------------------------------------------------------------
HOLD = ("import sys, time; from pathlib import Path; from scn.rundir import RunLock; "
        "lock = RunLock.acquire(Path(sys.argv[1])); print(lock.token, flush=True); time.sleep(60)")


@pytest.fixture
def hold(tmp_path):
    """``hold()``: ``run.lock`` taken by another live process; ``(its pid, its token)``."""
    procs = []

    def start():
        procs.append(subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path / "run.lock")],
                                      stdout=subprocess.PIPE, text=True))
        return procs[-1].pid, procs[-1].stdout.readline().strip()

    yield start
    for proc in procs:
        proc.kill()
        proc.wait()


def test_a_second_writer_is_refused_naming_the_holder(tmp_path, hold):
    import socket

    checkpointed_run(tmp_path / "run", saves=2, final=False)
    pid, _ = hold()
    before = tree(tmp_path)
    for resume in (True, False):
        with pytest.raises(ScnError) as err:
            RunDir(tmp_path / "run", {"algo": "test"}, resume=resume)
        message = str(err.value)
        assert "\n" not in message
        assert f"is being written by pid {pid} on {socket.gethostname()} since 20" in message
        assert "nothing was written" in message
    assert tree(tmp_path) == before


def test_a_lock_held_for_this_process_lets_it_write(tmp_path, hold, monkeypatch):
    """A sweep's training subprocess (its token in SCN_RUN_LOCKS) and a sweep training in this
    process (InlineExecutor) write the run under the sweep's lock, which stays the sweep's."""
    from scn.rundir import LOCKS_ENV, RunLock

    _, token = hold()
    monkeypatch.setenv(LOCKS_ENV, f"0123 {token}")
    RunDir(tmp_path / "run", {"algo": "test"}).close()
    assert RunLock.acquire(tmp_path / "run.lock") is None  # still held by the other process
    monkeypatch.delenv(LOCKS_ENV)
    with pytest.raises(ScnError, match="is being written by"):
        RunDir(tmp_path / "run", {"algo": "test"}, resume=True)

    ours = RunLock.acquire(tmp_path / "other.lock")
    try:
        RunDir(tmp_path / "other", {"algo": "test"}).close()
        assert ours.held and (tmp_path / "other.lock").exists()
    finally:
        ours.release()
    RunDir(tmp_path / "other", {"algo": "test"}, resume=True).close()  # free: taken, released
    assert not (tmp_path / "other.lock").exists()


def tree(path):
    return {p: p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


# -- the logs against the checkpoint ---------------------------------------------------------------
def logged_run(path):
    """Two checkpoints (episodes and progress rows before each), then a row neither counts."""
    run = RunDir(path, {"algo": "test"})
    run.open_logs(None)
    for i in (1, 2, 3):
        run.log_episodes([(10 * i, float(i), 5)])
        run.log_progress({"iteration": i}, {}, 10 * i)
        if i < 3:
            run.save_checkpoint({"iteration": i}, 10 * i)
    run.close()
    return path


def test_resume_checks_the_logs_against_the_checkpoint(tmp_path, capsys):
    from scn.rundir import read_checkpoint

    run = logged_run(tmp_path / "run")
    latest = read_checkpoint(run / "checkpoints" / "latest.ckpt")
    assert latest["version"] == 2 and set(latest["log_sha256"]) == {"episodes.csv",
                                                                     "progress.csv"}
    episodes = run / "episodes.csv"
    whole = episodes.read_bytes()
    # an edit after latest.ckpt's offset: cut off, as any row written after it
    episodes.write_bytes(whole.replace(b"3.0", b"9.0"))
    rd = RunDir(run, {"algo": "test"}, resume=True)
    assert rd.load_checkpoint()["timesteps"] == 20 and capsys.readouterr().err == ""
    rd.close()
    # an edit before it, after latest-1.ckpt's: resumed from latest-1.ckpt, said on stderr
    episodes.write_bytes(whole.replace(b"2.0", b"2.5"))
    rd = RunDir(run, {"algo": "test"}, resume=True)
    doc = rd.load_checkpoint()
    (warning,) = capsys.readouterr().err.splitlines()
    assert doc["timesteps"] == 10 and "latest.ckpt does not match the logs" in warning
    size = read_checkpoint(run / "checkpoints" / "latest.ckpt")["logs"]["episodes.csv"]
    assert f"the first {size} bytes of episodes.csv are not the ones" in warning
    rd.open_logs(doc)
    rd.close()
    assert rd.episode_returns == [1.0] and episodes.read_bytes() == whole[:doc["logs"][
        "episodes.csv"]]
    # before every checkpoint's: refused, nothing changed
    episodes.write_bytes(episodes.read_bytes().replace(b"1.0", b"1.5"))
    before = tree(run)
    with pytest.raises(ScnError, match="no intact checkpoint matches its logs") as err:
        RunDir(run, {"algo": "test"}, resume=True).load_checkpoint()
    assert "\n" not in str(err.value) and tree(run) == before


def test_logs_of_a_checkpoint_without_digests_are_checked_for_what_they_show(tmp_path):
    """Checkpoints written before the digests: a log shorter than the offset, a torn or a
    garbage row before it is refused; an edited value cannot be told."""
    from scn.rundir import log_damage

    data = b"timesteps,return,length\n10,1.0,5\n20,2.0,5\n"
    old = {"logs": {"episodes.csv": len(data)}}
    assert log_damage(old, "episodes.csv", data + b"30,3") is None  # after the offset: cut
    assert log_damage(old, "episodes.csv", data.replace(b"2.0", b"2.5")) is None  # unseen
    assert "missing" in log_damage(old, "episodes.csv", None)
    assert f"fewer than the {len(data)}" in log_damage(old, "episodes.csv", data[:-3])
    torn = data.replace(b"10,1.0,5\n", b"10,1.") + b"0,5\n"  # as long, a row torn
    assert "line 2" in log_damage(old, "episodes.csv", torn)
    garbage = data.replace(b"10,1.0,5", b"x,\x00,y!!!")
    assert "NUL" in log_damage(old, "episodes.csv", garbage)
    assert "line 2" in log_damage(old, "episodes.csv", data.replace(b"10,1.0,5", b"ab,cd,ef"))
    new = {**old, "log_sha256": {"episodes.csv": "0" * 64}}
    assert "are not the ones the checkpoint counts" in log_damage(new, "episodes.csv", data)


def test_no_checkpoint_left_is_said_on_stderr(tmp_path, capsys):
    run = logged_run(tmp_path / "run")
    for ckpt in (run / "checkpoints").iterdir():
        ckpt.unlink()
    rd = RunDir(run, {"algo": "test"}, resume=True)
    assert rd.load_checkpoint() is None
    rd.close()
    (warning,) = capsys.readouterr().err.splitlines()
    assert warning == (f"scn: warning: {run} has no checkpoint (they were deleted, or it was "
                       "stopped before its first): training it from the start, without the 3 "
                       "iteration(s) in its progress.csv")


def test_the_summary_is_written_only_from_the_logs_this_run_wrote(tmp_path):
    rd = RunDir(tmp_path / "run", {"algo": "test"})
    rd.open_logs(None)
    rd.log_episodes([(10, 1.0, 5)])
    rd.log_progress({"iteration": 1}, {}, 10)
    (tmp_path / "run" / "episodes.csv").write_bytes(b"timesteps,return,length\n10,7.0,5\n")
    with pytest.raises(ScnError, match=r"episodes\.csv changed while the run trained"):
        rd.write_summary({})
    rd.close()
    assert not (tmp_path / "run" / "summary.json").exists()
