"""The run directory's logs: CSVs and the TensorBoard event file, read back as TensorBoard would."""

from __future__ import annotations

import csv
import struct

import pytest
from tensorboardX.proto import event_pb2

from scn.errors import ScnError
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
