"""Sweeps: run-directory planning, locks, kill + rerun, failures, evaluations, the Ray executor.

Every training run is a real ``scn train`` subprocess on InvertedPendulum-v5 with a tiny PPO
(4 iterations of 64 steps); a persistent JAX compilation cache shared by the module's
subprocesses keeps each run to a few seconds of start-up.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scn.cli import main
from scn.experiments.sweep import (
    Cell,
    Evaluation,
    LocalExecutor,
    RunLock,
    Sweep,
    plan_run,
    run_sweep,
)
from scn.trainers.ppo import PPOConfig

ENV = "InvertedPendulum-v5"
TINY = PPOConfig(num_steps=64, num_minibatches=2, update_epochs=1)
TINY_FLAGS = ["--ppo.num-steps", "64", "--ppo.num-minibatches", "2", "--ppo.update-epochs", "1",
              "--checkpoint-every", "1", "--budget", "256"]
EVAL_FIELDS = {"env_id", "algo", "policy", "seed", "module", "noise", "noise_std", "episodes",
               "mean_return", "std_return", "returns", "sources"}


def cell(policy: str, seed: int) -> Cell:
    return Cell("ppo", ENV, policy, seed, 256, TINY, checkpoint_every=1)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = tmp_path_factory.mktemp("jax-cache")
    return {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache),
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
            "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "-1"}


def sweep_args(out, seeds=("1", "2"), extra=()):
    return ["sweep", "--envs", ENV, "--policies", "scn-16", "mlp-64", "--seeds", *seeds,
            "--out", str(out), "--workers", "2", *TINY_FLAGS, *extra]


def corrupt_run(root: Path, c: Cell) -> Path:
    """A partial run of ``c`` whose checkpoint is garbage: resuming it must fail."""
    path = root / c.run_dir
    (path / "checkpoints").mkdir(parents=True)
    (path / "config.json").write_text(json.dumps(c.expected_config()))
    (path / "checkpoints" / "latest.ckpt").write_bytes(b"\x00garbage")
    return path


def status_lines(stdout: str) -> dict[str, str]:
    """run dir -> status word, from the ``[i/n] status run_dir ...`` lines."""
    out = {}
    for line in stdout.splitlines():
        if line.startswith("["):
            _, status, run_dir, *_ = line.split()
            out[run_dir] = status
    return out


# -- planning and locks (no training) ----------------------------------------------------------
def test_plan_run_states(tmp_path):
    c = cell("scn-16", 1)
    path = tmp_path / c.run_dir
    assert plan_run(c, path).action == "start"
    path.mkdir(parents=True)
    assert plan_run(c, path).action == "start"  # empty
    (path / "checkpoints").mkdir()
    assert plan_run(c, path).action == "start"  # killed before config.json: left empty again
    assert list(path.iterdir()) == []
    (path / "config.json").write_text(json.dumps(c.expected_config()))
    assert plan_run(c, path).action == "resume"  # no checkpoint yet: RunDir starts it afresh
    (path / "summary.json").write_text("{}")
    assert plan_run(c, path).action == "skip"
    other = Cell("ppo", ENV, "scn-16", 1, 512, TINY, checkpoint_every=1)
    plan = plan_run(other, path)
    assert plan.action == "refuse" and "total_timesteps: 256 there, 512 now" in plan.reason
    (path / "config.json").write_text("{torn")
    assert plan_run(c, path).action == "refuse" and "corrupt" in plan_run(c, path).reason
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert "no config.json" in plan_run(c, foreign).reason
    assert (foreign / "notes.txt").read_text() == "mine" and (path / "config.json").exists()


def test_lock_is_exclusive_and_never_stale(tmp_path):
    lock_path = tmp_path / "seed-1.lock"
    lock = RunLock.acquire(lock_path)
    assert lock is not None and RunLock.acquire(lock_path) is None
    assert RunLock.holder(lock_path).startswith(f"pid {os.getpid()} on ")
    lock.release()
    assert not lock_path.exists()
    # a lock file left by a dead process holds no flock: it is taken over
    lock_path.write_text("999999999 elsewhere\n")
    again = RunLock.acquire(lock_path)
    assert again is not None
    again.release()


# -- the local executor: kill, rerun, failures, evaluations ------------------------------------
@pytest.fixture(scope="module")
def killed_and_rerun(tmp_path_factory, env, scn_cli):
    """A 2 x 2 sweep SIGKILLed (its whole process group) once a run has finished, then rerun."""
    out = tmp_path_factory.mktemp("sweep") / "runs"
    log = out.parent / "first.log"
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "scn.cli", *sweep_args(out)], stdout=f,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
    deadline = time.time() + 240
    finished: list[Path] = []
    while time.time() < deadline and not finished and proc.poll() is None:
        finished = list(out.glob("*/*/*/seed-*/summary.json"))
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert finished, log.read_text()
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns)
              for p in out.glob("*/*/*/seed-*/summary.json")}
    assert len(before) < 4, "the sweep finished before it could be killed"
    res = scn_cli(*sweep_args(out), env=env)
    return out, before, res


def test_killed_sweep_reruns_without_redoing_finished_runs(killed_and_rerun):
    out, before, res = killed_and_rerun
    assert res.returncode == 0, res.stdout + res.stderr
    statuses = status_lines(res.stdout)
    for summary, (data, mtime) in before.items():
        run_dir = summary.parent.relative_to(out).as_posix()
        assert statuses[run_dir] == "skipped"
        assert summary.read_bytes() == data and summary.stat().st_mtime_ns == mtime
    assert len(statuses) == 4 and set(statuses.values()) <= {"skipped", "resumed", "done"}
    assert len(list(out.glob("*/*/*/seed-*/summary.json"))) == 4
    assert not list(out.rglob("*.lock"))  # the killed sweep's locks were taken over, released
    last = res.stdout.strip().splitlines()[-1]
    assert last.startswith("sweep sweep: 4 runs:") and "0 failed" in last
    manifest = json.loads((out / "sweep.json").read_text())
    assert [c["path"] for c in manifest["cells"]] == [
        f"{ENV}/ppo/{p}/seed-{s}" for s in (1, 2) for p in ("scn-16", "mlp-64")]
    assert all(c["status"] == "finished" for c in manifest["cells"])
    logs = (out / ENV / "ppo" / "scn-16" / "seed-1.log").read_text()
    assert "scn train --env InvertedPendulum-v5" in logs


def test_killing_the_sweep_alone_stops_its_training_runs(tmp_path, env):
    """The training subprocesses die with the sweep (parent-death signal): nothing goes on
    training unsupervised, and each run's lock is free for the next sweep at once."""
    out = tmp_path / "runs"
    args = ["sweep", "--envs", ENV, "--policies", "scn-16", "--seeds", "1", "--out", str(out),
            "--workers", "1", "--ppo.num-steps", "64", "--ppo.num-minibatches", "2",
            "--ppo.update-epochs", "1", "--budget", "1000000"]
    proc = subprocess.Popen([sys.executable, "-m", "scn.cli", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    progress = out / cell("scn-16", 1).run_dir / "progress.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not progress.exists():
        time.sleep(0.05)
    assert progress.exists(), "the run never started"
    os.kill(proc.pid, signal.SIGKILL)  # the sweep only, not its process group
    proc.wait()
    lock_path = progress.parent.with_name("seed-1.lock")
    deadline = time.time() + 10
    lock = None
    while time.time() < deadline and lock is None:
        lock = RunLock.acquire(lock_path)
        time.sleep(0.05)
    assert lock is not None, "the training process outlived its sweep"
    lock.release()
    rows = progress.read_text().count("\n")
    time.sleep(0.5)
    assert progress.read_text().count("\n") == rows  # nothing is training it any more


def test_scn_train_on_a_run_a_sweep_trains_is_refused(tmp_path, env, scn_cli):
    """The sweep's lock is the run directory's: ``scn train --resume`` on a run a sweep trains
    gets one line naming the sweep and writes nothing, while the sweep's own training process
    (told by SCN_RUN_LOCKS that its lock is held for it) goes on."""
    out = tmp_path / "runs"
    args = ["sweep", "--envs", ENV, "--policies", "scn-16", "--seeds", "1", "--out", str(out),
            "--workers", "1", *TINY_FLAGS[:-2], "--budget", "1000000"]
    sweep = subprocess.Popen([sys.executable, "-m", "scn.cli", *args], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
    run = out / cell("scn-16", 1).run_dir
    try:
        wait_for(lambda: logged_iterations(run) >= 2, 240)
        # the sweep's own command line (its log's first line), resumed
        header = run.with_name("seed-1.log").read_text().strip().splitlines()[0]
        res = scn_cli(*header.split(": scn ", 1)[1].split(), "--resume", env=env)
        at = logged_iterations(run)
        wait_for(lambda: logged_iterations(run) > at, 60)
    finally:
        os.killpg(sweep.pid, signal.SIGKILL)
        sweep.wait()
    assert res.returncode == 2 and "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith(f"scn: error: {run} is being written by pid {sweep.pid} on "
                           f"{socket.gethostname()} since 20")
    assert logged_iterations(run) > at


def logged_iterations(run: Path) -> int:
    """The whole rows of progress.csv, once checked to be iterations 1, 2, ... once each."""
    if not (run / "progress.csv").exists():
        return 0
    rows = (run / "progress.csv").read_text().splitlines()
    whole = [r.split(",") for r in rows[1:] if r.count(",") == rows[0].count(",")]
    assert [int(r[0]) for r in whole] == list(range(1, len(whole) + 1))
    return len(whole)


def wait_for(condition, timeout: float) -> None:
    deadline = time.time() + timeout
    while not condition():
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)


def test_failed_run_is_reported_and_the_others_finish(killed_and_rerun, env, scn_cli):
    out = killed_and_rerun[0]
    bad = corrupt_run(out, cell("scn-16", 3))
    snapshot = {p: p.read_bytes() for p in bad.rglob("*") if p.is_file()}
    held = [RunLock.acquire(out / ENV / "ppo" / p / "seed-4.lock") for p in ("scn-16", "mlp-64")]
    try:
        res = scn_cli(*sweep_args(out, seeds=("1,2,3,4",)), env=env)
    finally:
        for lock in held:
            lock.release()
    assert res.returncode == 2, res.stdout + res.stderr
    statuses = status_lines(res.stdout)
    assert statuses[f"{ENV}/ppo/scn-16/seed-3"] == "failed"
    assert statuses[f"{ENV}/ppo/mlp-64/seed-3"] == "done"
    assert statuses[f"{ENV}/ppo/scn-16/seed-4"] == statuses[f"{ENV}/ppo/mlp-64/seed-4"] == "busy"
    assert [statuses[f"{ENV}/ppo/{p}/seed-{s}"] for s in (1, 2) for p in ("scn-16", "mlp-64")] \
        == ["skipped"] * 4
    assert "corrupt or truncated" in res.stdout
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("scn: error: 1 of 8 runs failed")
    assert "scn-16/seed-3" in err[0] and "corrupt or truncated" in err[0]
    assert {p: p.read_bytes() for p in bad.rglob("*") if p.is_file()} == snapshot
    manifest = json.loads((out / "sweep.json").read_text())
    failed = [c for c in manifest["cells"] if c.get("status") == "failed"]
    assert [c["path"] for c in failed] == [f"{ENV}/ppo/scn-16/seed-3"]


def test_evaluations_written_once_with_the_report_fields(killed_and_rerun):
    out = killed_and_rerun[0]
    scn, mlp = cell("scn-16", 1), cell("mlp-64", 2)
    evals = (Evaluation("run", (scn,), "full", "action", 0.5, episodes=2),
             Evaluation("run", (scn,), "linear", episodes=2),
             Evaluation("run", (mlp,), "full", "obs", 0.1, episodes=2))
    lines: list[str] = []
    result = run_sweep(Sweep("sweep", (scn, mlp), evals), out, LocalExecutor(1), lines.append)
    assert result.ok and result.skipped == 2 and result.evals_written == 3, lines
    doc = json.loads((out / "evals" / ENV / "ppo" / "scn-16" / "seed-1" /
                      "full_action_0.5.json").read_text())
    assert set(doc) == EVAL_FIELDS
    assert (doc["policy"], doc["seed"], doc["noise"], doc["noise_std"], doc["episodes"]) == \
        ("scn-16", 1, "action", 0.5, 2)
    assert len(doc["returns"]) == 2 and doc["sources"] == [scn.run_dir]
    assert (out / "evals" / ENV / "ppo" / "mlp-64" / "seed-2" / "full_obs_0.1.json").is_file()
    assert (out / "evals" / ENV / "ppo" / "scn-16" / "seed-1" / "linear_none_0.json").is_file()
    again = run_sweep(Sweep("sweep", (scn, mlp), evals), out, LocalExecutor(1), lines.append)
    assert again.evals_skipped == 3 and again.evals_written == 0


@pytest.mark.slow  # CI's second pass (pyproject.toml)
def test_experiment_run_learned_structure(tmp_path, env, scn_cli):
    out = tmp_path / "ls"
    res = scn_cli("experiment", "run", "learned-structure", "--envs", ENV, "--seeds", "1",
                  "--algos", "ppo", "--workers", "2", "--out", str(out), "--no-report",
                  *TINY_FLAGS, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "6 evaluations: 6 written" in res.stdout.strip().splitlines()[-1]
    evals = sorted(p.relative_to(out / "evals" / ENV / "ppo").as_posix()
                   for p in (out / "evals").rglob("*.json"))
    assert evals == ["linear/seed-1/full_none_0.json", "mlp-16/seed-1/full_none_0.json",
                     "pseudo-scn-16/seed-1/full_none_0.json", "scn-16/seed-1/full_none_0.json",
                     "scn-16/seed-1/linear_none_0.json", "scn-16/seed-1/nonlinear_none_0.json"]
    pseudo = json.loads((out / "evals" / ENV / "ppo" / "pseudo-scn-16" / "seed-1" /
                         "full_none_0.json").read_text())
    assert set(pseudo) == EVAL_FIELDS and pseudo["episodes"] == 10
    assert pseudo["sources"] == [f"{ENV}/ppo/linear/seed-1", f"{ENV}/ppo/mlp-16/seed-1"]
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["experiment"] == "learned-structure" and len(manifest["evaluations"]) == 6
    # scn report OUT: the report of the finished experiment
    pytest.importorskip("scn.experiments.report")
    pytest.importorskip("matplotlib")
    main(["report", str(out), "--out", str(tmp_path / "report")])
    assert (tmp_path / "report" / "report.md").is_file()


# -- the Ray executor --------------------------------------------------------------------------
@pytest.mark.slow  # CI's second pass (pyproject.toml)
def test_ray_executor_local_instance(tmp_path, env, scn_cli):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    corrupt_run(out, cell("scn-16", 2))
    res = scn_cli("sweep", "--envs", ENV, "--policies", "scn-16", "--seeds", "1", "2",
                  "--out", str(out), "--executor", "ray", "--workers", "2", *TINY_FLAGS, env=env)
    assert res.returncode == 2, res.stdout + res.stderr
    statuses = status_lines(res.stdout)
    assert statuses == {f"{ENV}/ppo/scn-16/seed-1": "done", f"{ENV}/ppo/scn-16/seed-2": "failed"}
    assert "ray executor, 2 at a time" in res.stdout and "corrupt or truncated" in res.stderr
    assert (out / ENV / "ppo" / "scn-16" / "seed-1" / "summary.json").is_file()
