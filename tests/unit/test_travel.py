"""Runs that travel (``scn.experiments.sweep.travel``): incremental snapshots, installing them
into the driver's runs directory in a resumable order, refusing archives that reach outside it,
and the node side of the Ray task without Ray (``train_on_node`` called directly)."""

import io
import os
import sys
import tarfile
from pathlib import Path

import pytest

from scn.errors import ScnError
from scn.experiments.sweep import RunLock, travel
from scn.experiments.sweep.ray_executor import sees_driver_files, train_on_node, with_out


def fake_run(path: Path) -> None:
    (path / "checkpoints").mkdir(parents=True)
    (path / "config.json").write_text('{"a": 1}')
    (path / "episodes.csv").write_text("timesteps,return,length\n")
    (path / "checkpoints" / "latest.ckpt").write_bytes(b"ckpt-1")
    (path / ".episodes.csv.123.tmp").write_text("half-written")


def test_snapshots_send_each_version_once_and_skip_temporary_files(tmp_path):
    run = tmp_path / "node" / "seed-1"
    fake_run(run)
    shipped: dict = {}
    first = travel.read_archive(travel.snapshot(run, shipped))
    assert [f[0] for f in first] == ["checkpoints/latest.ckpt", "config.json", "episodes.csv"]
    assert travel.snapshot(run, shipped) == b""  # nothing changed
    with open(run / "episodes.csv", "a") as f:
        f.write("64,-1.5,64\n")
    (run / "summary.json").write_text("{}")
    (run / "policy.scn").write_bytes(b"policy")
    second = travel.read_archive(travel.snapshot(run, shipped))
    # read order: checkpoints before logs, summary and policy last
    assert [f[0] for f in second] == ["episodes.csv", "policy.scn", "summary.json"]


def test_install_builds_a_new_run_atomically_then_updates_it_in_order(tmp_path, monkeypatch):
    node, driver = tmp_path / "node" / "seed-1", tmp_path / "runs" / "seed-1"
    fake_run(node)
    (node / "config.json").chmod(0o600)
    shipped: dict = {}
    assert travel.install(driver, travel.snapshot(node, shipped)) == 3
    assert (driver / "config.json").read_text() == '{"a": 1}'
    assert (driver / "config.json").stat().st_mode & 0o777 == 0o600
    assert not list(driver.parent.glob(".*"))  # the temporary build was renamed into place
    # an update: the order keeps the directory resumable at every instant
    for name, data in [("checkpoints/latest-1.ckpt", b"ckpt-1"), ("checkpoints/latest.ckpt",
                       b"ckpt-2"), ("episodes.csv", b"longer"), ("summary.json", b"{}"),
                       ("policy.scn", b"p")]:
        (node / name).write_bytes(data)
    written = []
    real = travel._write
    monkeypatch.setattr(travel, "_write", lambda p, m, d: (written.append(
        p.relative_to(driver).as_posix()), real(p, m, d)))
    travel.install(driver, travel.snapshot(node, shipped))
    assert written == ["episodes.csv", "checkpoints/latest-1.ckpt", "checkpoints/latest.ckpt",
                       "policy.scn", "summary.json"]
    assert (driver / "checkpoints" / "latest.ckpt").read_bytes() == b"ckpt-2"
    assert travel.install(driver, b"") == 0


def test_a_rotated_checkpoint_travels_as_a_link_not_as_its_bytes(tmp_path):
    node, driver = tmp_path / "node" / "seed-1", tmp_path / "runs" / "seed-1"
    fake_run(node)
    shipped: dict = {}
    travel.install(driver, travel.snapshot(node, shipped))
    ckpt = node / "checkpoints"
    os.replace(ckpt / "latest.ckpt", ckpt / "latest-1.ckpt")  # what RunDir does
    (ckpt / "latest.ckpt").write_bytes(b"ckpt-2" * 1000)
    archive = travel.snapshot(node, shipped)
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        kinds = {m.name: (m.islnk(), m.linkname) for m in tar}
    assert kinds == {"checkpoints/latest-1.ckpt": (True, "checkpoints/latest.ckpt"),
                     "checkpoints/latest.ckpt": (False, "")}
    travel.install(driver, archive)
    assert (driver / "checkpoints" / "latest-1.ckpt").read_bytes() == b"ckpt-1"
    assert (driver / "checkpoints" / "latest.ckpt").read_bytes() == b"ckpt-2" * 1000
    with pytest.raises(ScnError, match="which the run directory here does not hold"):
        travel.install(tmp_path / "elsewhere", archive)


@pytest.mark.parametrize("name", ["../escape", "/abs/path", "checkpoints/../../x"])
def test_an_archive_reaching_outside_the_run_is_refused(tmp_path, name):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        info = tarfile.TarInfo(name)
        info.size = 1
        tar.addfile(info, io.BytesIO(b"x"))
    with pytest.raises(ScnError, match="not a file inside the run directory"):
        travel.install(tmp_path / "run", buf.getvalue())
    with pytest.raises(ScnError, match="not a readable archive"):
        travel.install(tmp_path / "run", b"garbage")
    assert not (tmp_path / "run").exists() and not (tmp_path.parent / "escape").exists()


def test_pack_and_unpack_round_trip(tmp_path):
    run = tmp_path / "a" / "seed-1"
    fake_run(run)
    copy = tmp_path / "b" / "seed-1"
    travel.unpack(travel.pack(run), copy)
    assert sorted(travel.run_files(copy)) == sorted(travel.run_files(run))
    assert travel.snapshot(copy, travel.mark_shipped(copy)) == b""


def test_the_lock_token_tells_a_node_whether_it_sees_the_driver_s_files(tmp_path):
    lock = RunLock.acquire(tmp_path / "seed-1.lock")
    try:
        assert len(lock.token) == 16 and sees_driver_files(str(lock.path), lock.token)
        assert not sees_driver_files(str(lock.path), "0" * 16)
        assert not sees_driver_files(str(tmp_path / "elsewhere.lock"), lock.token)
        assert RunLock.holder(lock.path).split()[1] == str(os.getpid())
        assert lock.token not in RunLock.holder(lock.path)
    finally:
        lock.release()


# a stand-in for ``scn train``: writes a run with two checkpoints into its --out, then fails or
# succeeds as told (the real CLI costs seconds of imports; the cluster tests run it)
FAKE_TRAIN = """
import os, sys, time
out = sys.argv[sys.argv.index("--out") + 1]
os.makedirs(out + "/checkpoints")
open(out + "/config.json", "w").write("{}")
for k in (1, 2):
    open(out + "/episodes.csv", "a").write(f"{k}\\n")
    os.replace(out + "/checkpoints/latest.ckpt", out + "/checkpoints/latest-1.ckpt") if k > 1 \\
        else None
    open(out + "/checkpoints/latest.ckpt", "w").write(f"ckpt-{k}")
    time.sleep(0.5)
print("training output")
if "--fail" in sys.argv:
    sys.exit("scn: error: boom")
open(out + "/summary.json", "w").write("{}")
"""


@pytest.fixture
def node(tmp_path, monkeypatch):
    """The node side of the Ray task, outside Ray, with the fake trainer: ``(run, scratch)``."""
    from scn.experiments.sweep import ray_executor

    scratch = tmp_path / "scratch"
    monkeypatch.setenv("SCN_RAY_SCRATCH", str(scratch))
    monkeypatch.setattr(ray_executor, "train_command",
                        lambda args, die_with_parent: [sys.executable, "-c", FAKE_TRAIN, *args])

    def run(*extra: str, files: str = "ship", lock: str = "no.lock"):
        args = ["train", "--out", str(tmp_path / "runs" / "seed-1"), *extra]
        return list(train_on_node(args, files, str(tmp_path / lock), "t", "unused", [],
                                  poll_s=0.05))
    return run, scratch


def test_the_node_ships_each_checkpoint_then_the_end(node, tmp_path):
    run, scratch = node
    shipments = run()
    assert len(shipments) >= 3 and shipments[-1].final and shipments[-1].returncode == 0
    assert not any(s.final for s in shipments[:-1])
    driver = tmp_path / "driver" / "seed-1"
    for s in shipments[:2]:  # each checkpoint is at the driver as soon as it is written
        travel.install(driver, s.archive)
    assert (driver / "checkpoints" / "latest.ckpt").read_text() == "ckpt-2"
    assert not (driver / "summary.json").exists()
    for s in shipments[2:]:
        travel.install(driver, s.archive)
    assert (driver / "summary.json").is_file() and (driver / "episodes.csv").read_text() == "1\n2\n"
    log = b"".join(s.log for s in shipments)
    assert log.count(b"files shipped to the driver") == 1 and log.endswith(b"training output\n")
    assert list(scratch.iterdir()) == [] and not (tmp_path / "runs").exists()


def test_the_node_ships_a_failed_run_s_error_line(node, tmp_path):
    run, scratch = node
    assert with_out(["--out", "A"], "X") == ["--out", "X"]
    last = run("--fail")[-1]
    assert last.final and last.returncode == 1 and last.error == "scn: error: boom"
    assert list(scratch.iterdir()) == []
    (refused,) = run(files="shared")
    assert refused.returncode == 2 and "does not see the driver's runs directory" in refused.error
    assert "\n" not in refused.error
