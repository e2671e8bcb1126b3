"""The run directory's logs: CSVs and the TensorBoard event file, read back as TensorBoard would."""

from __future__ import annotations

import csv
import struct

import pytest
from tensorboardX.proto import event_pb2

from scn.rundir import EventLog, RunDir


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
