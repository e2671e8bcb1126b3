"""The sweep scheduler with an in-memory executor, cells read from the trainer registry, and the
inline executor training a trainer registered only in this process (no subprocess, no JAX run).
"""

import json
import os
import socket
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import pytest

from scn.cli import main
from scn.errors import ScnError
from scn.experiments.sweep import (
    Cell,
    Evaluation,
    Executor,
    InlineExecutor,
    Job,
    Outcome,
    RunLock,
    Sweep,
    algos,
    make_executor,
    preview_sweep,
    run_sweep,
    scheduler,
)
from scn.trainers.base import Iteration, Trainer, register, unregister
from scn.trainers.ppo import PPOConfig


# -- a trainer that needs no env ---------------------------------------------------------------
@dataclass(frozen=True)
class ToyConfig:
    steps: int = 8
    """Env steps per iteration."""
    fail_at: int = -1
    """Iteration that raises a ScnError (-1: none)."""

    def __post_init__(self):
        if self.steps < 1:
            raise ScnError(f"ToyConfig.steps must be at least 1, got {self.steps}")


class ToyLearner:
    def __init__(self, run, cfg: ToyConfig):
        self.cfg, self.total_timesteps = cfg, run.total_timesteps

    def done(self, iteration, timesteps):
        return timesteps >= self.total_timesteps

    def start(self):
        pass

    def iterate(self, iteration):
        if iteration == self.cfg.fail_at:
            raise ScnError(f"toy: iteration {iteration} fails")
        n = self.cfg.steps
        return Iteration(n, [(n, float(iteration), n)], {"loss": 0.0}, {})

    def state_dict(self):
        return {"n": 0}

    def load_state_dict(self, state):
        pass

    def save_policy(self, path: Path, metadata):
        path.write_text(json.dumps(metadata))

    def summary_extra(self, iteration):
        return {}

    def close(self):
        pass


TOY = Trainer("toy", ToyConfig, ToyLearner, backends=("gymnasium",), policy_family="ppo")


@pytest.fixture(autouse=True)
def toy_trainer():
    register(TOY)
    yield TOY
    unregister("toy")


def toy(seed: int, budget: int = 16, **config) -> Cell:
    return Cell("toy", "Toy-v0", "mlp-4", seed, budget, config or None)


# -- an executor that trains nothing -----------------------------------------------------------
class FakeExecutor(Executor):
    """Jobs end in submission order when waited on, as ``behaviour[run_dir]`` says: ``ok``
    (writes config.json and summary.json, exit 0), ``fail`` (exit 2 with an error line),
    ``silent`` (exit 0 without a summary) or ``interrupt`` (raises KeyboardInterrupt)."""

    def __init__(self, slots: int = 2, behaviour: dict[str, str] | None = None):
        self.slots, self.behaviour = slots, behaviour or {}
        self.queue: deque[Job] = deque()
        self.submitted: list[Job] = []
        self.max_running, self.closed = 0, False

    @property
    def running(self) -> int:
        return len(self.queue)

    def submit(self, job: Job) -> None:
        assert len(self.queue) < self.slots
        assert job.lock.held and RunLock.acquire(job.lock.path) is None  # held while it trains
        self.queue.append(job)
        self.submitted.append(job)
        self.max_running = max(self.max_running, len(self.queue))

    def wait(self) -> tuple[Job, Outcome]:
        job = self.queue.popleft()
        what = self.behaviour.get(job.cell.run_dir, "ok")
        if what == "interrupt":
            raise KeyboardInterrupt
        if what == "fail":
            return job, Outcome(2, "scn: error: boom")
        if what == "ok":
            job.path.mkdir(parents=True, exist_ok=True)
            (job.path / "config.json").write_text(json.dumps(job.cell.expected_config()))
            (job.path / "summary.json").write_text(json.dumps(
                {"final_reward": 1.5, "average_episodic_reward": 0.5}))
        return job, Outcome(0)

    def close(self) -> None:
        self.closed = True
        self.queue.clear()


class TimedExecutor(FakeExecutor):
    """FakeExecutor on a fake clock: every run takes ``seconds``, two at a time."""

    def __init__(self, clock: list[float], seconds: float):
        super().__init__(slots=2)
        self.clock, self.seconds = clock, seconds

    def submit(self, job: Job) -> None:
        job.started = self.clock[0]
        super().submit(job)

    def wait(self) -> tuple[Job, Outcome]:
        self.clock[0] = max(self.clock[0], self.queue[0].started + self.seconds)
        return super().wait()


def test_time_to_go_counts_what_runs_in_flight_have_left(tmp_path, monkeypatch):
    """Four 600 s runs two at a time: when the first ends, the second (started with it) is
    about done, so 1,200 s of work are left, 10 min on two slots (not 3 x 600 / 2 = 15)."""
    clock = [1000.0]
    monkeypatch.setattr(scheduler, "time", SimpleNamespace(time=lambda: clock[0]))
    lines = []
    run_sweep(Sweep("s", tuple(toy(s) for s in range(1, 5))), tmp_path,
              TimedExecutor(clock, 600.0), lines.append)
    assert "3 to go, about 10 min at 600 s a run, 2 at a time" in lines[0]
    assert "2 to go, about 10 min at 600 s a run" in lines[1]  # the third run has just begun
    assert "1 to go, about 0 min" in lines[2]  # the fourth began with the third


def finished_run(root: Path, c: Cell, summary: bool = True) -> Path:
    path = root / c.run_dir
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps(c.expected_config()))
    if summary:
        (path / "summary.json").write_text("{}")
    return path


def manifest_status(root: Path) -> dict[str, dict]:
    doc = json.loads((root / "sweep.json").read_text())
    return {c["path"]: {k: c[k] for k in ("status", "error") if k in c} for c in doc["cells"]}


# -- the scheduler -----------------------------------------------------------------------------
def test_launches_up_to_slots_and_counts_done(tmp_path):
    cells = tuple(toy(s) for s in range(1, 6))
    ex, lines = FakeExecutor(slots=2), []
    result = run_sweep(Sweep("s", cells), tmp_path, ex, lines.append)
    assert ex.max_running == 2 and [j.cell for j in ex.submitted] == list(cells)
    assert not any(j.resume for j in ex.submitted) and ex.closed
    assert (result.runs, result.done, result.resumed, result.skipped, result.busy) == \
        (5, 5, 0, 0, 0) and result.ok
    assert lines[0].startswith("[1/5] done     Toy-v0/toy/mlp-4/seed-1  ")
    assert "final 1.5, average 0.5; 4 to go, about 0 min at 0 s a run, 2 at a time" in lines[0]
    assert "to go" not in lines[4]  # the last run
    assert lines[-1] == "sweep s: 5 runs: 5 done, 0 resumed, 0 skipped, 0 busy, 0 failed"
    assert not list(tmp_path.rglob("*.lock"))
    assert manifest_status(tmp_path) == {c.run_dir: {"status": "finished"} for c in cells}


def test_one_slot_runs_one_at_a_time(tmp_path):
    ex = FakeExecutor(slots=1)
    result = run_sweep(Sweep("s", (toy(1), toy(2), toy(3))), tmp_path, ex, lambda _: None)
    assert ex.max_running == 1 and result.done == 3


def test_skips_finished_resumes_partial_refuses_foreign(tmp_path):
    done, partial, foreign, other, new = (toy(s) for s in range(1, 6))
    finished_run(tmp_path, done)
    finished_run(tmp_path, partial, summary=False)
    (tmp_path / foreign.run_dir).mkdir(parents=True)
    (tmp_path / foreign.run_dir / "notes.txt").write_text("mine")
    finished_run(tmp_path, toy(4, budget=32), summary=False)  # other settings, same directory
    ex, lines = FakeExecutor(), []
    result = run_sweep(Sweep("s", (done, partial, foreign, other, new)), tmp_path, ex,
                       lines.append)
    assert [(j.cell, j.resume) for j in ex.submitted] == [(partial, True), (new, False)]
    assert (result.skipped, result.resumed, result.done) == (1, 1, 1)
    assert [d for d, _ in result.failed] == [foreign.run_dir, other.run_dir]
    assert "no config.json" in result.failed[0][1]
    assert "total_timesteps: 32 there, 16 now" in result.failed[1][1]
    assert (tmp_path / foreign.run_dir / "notes.txt").read_text() == "mine"
    assert json.loads((tmp_path / other.run_dir / "config.json").read_text())[
        "total_timesteps"] == 32
    assert (tmp_path / done.run_dir / "summary.json").read_text() == "{}"
    assert any(ln.startswith("[1/5] skipped  ") and "(finished earlier)" in ln for ln in lines)
    status = manifest_status(tmp_path)
    assert status[done.run_dir] == status[partial.run_dir] == {"status": "finished"}
    assert status[foreign.run_dir]["status"] == "failed"
    assert "no config.json" in status[foreign.run_dir]["error"]


def test_busy_run_is_reported_and_left_to_its_holder(tmp_path):
    mine, theirs = toy(1), toy(2)
    lock_path = tmp_path / (theirs.run_dir + ".lock")
    held = RunLock.acquire(lock_path)
    try:
        ex, lines = FakeExecutor(), []
        result = run_sweep(Sweep("s", (mine, theirs)), tmp_path, ex, lines.append)
        assert [j.cell for j in ex.submitted] == [mine]
        assert (result.done, result.busy) == (1, 1) and result.ok
        assert any(ln.startswith("[2/2] busy     ") and "locked by" in ln for ln in lines)
        assert manifest_status(tmp_path)[theirs.run_dir] == {"status": "busy"}
        assert lock_path.exists() and RunLock.acquire(lock_path) is None  # still theirs
        assert not (tmp_path / theirs.run_dir).exists()
    finally:
        held.release()


def test_failed_runs_are_counted_recorded_and_raised(tmp_path):
    ok, bad, silent = toy(1), toy(2), toy(3)
    ex = FakeExecutor(behaviour={bad.run_dir: "fail", silent.run_dir: "silent"})
    lines = []
    result = run_sweep(Sweep("s", (ok, bad, silent)), tmp_path, ex, lines.append)
    assert result.done == 1 and not result.ok
    assert result.failed == [(bad.run_dir, "scn: error: boom"),
                             (silent.run_dir, "no summary.json was written")]
    assert any(ln.strip() == f"log: {tmp_path / bad.run_dir}.log" for ln in lines)
    status = manifest_status(tmp_path)
    assert status[bad.run_dir] == {"status": "failed", "error": "scn: error: boom"}
    assert status[ok.run_dir] == {"status": "finished"}
    assert not list(tmp_path.rglob("*.lock"))
    with pytest.raises(ScnError, match=r"^2 of 3 runs failed: .*seed-2 \(scn: error: boom\)"):
        result.raise_for_failures()


def test_interrupt_closes_the_executor_and_releases_every_lock(tmp_path):
    cells = (toy(1), toy(2), toy(3))
    ex = FakeExecutor(slots=2, behaviour={cells[0].run_dir: "interrupt"})
    with pytest.raises(KeyboardInterrupt):
        run_sweep(Sweep("s", cells), tmp_path, ex, lambda _: None)
    assert ex.closed and len(ex.submitted) == 2
    assert not list(tmp_path.rglob("*.lock"))
    for c in cells[:2]:
        lock = RunLock.acquire(tmp_path / (c.run_dir + ".lock"))
        assert lock is not None
        lock.release()


# -- cells and the trainer registry ------------------------------------------------------------
def test_cells_read_the_registry(toy_trainer):
    assert "toy" in algos() and algos()[:2] == ("ppo", "es")
    c = toy(1, fail_at=0)
    assert c.config == ToyConfig(fail_at=0) and toy(1).config == ToyConfig()
    assert c.trainer is toy_trainer and c.run_dir == "Toy-v0/toy/mlp-4/seed-1"
    args = c.train_args("/tmp/x", resume=False)
    assert args[args.index("--algo") + 1] == "toy"
    assert args[-2:] == ["--toy.fail-at", "0"] and "--toy.steps" not in args
    expected = c.expected_config()
    assert expected["algo"] == "toy" and expected["toy"] == {"steps": 8, "fail_at": 0}
    assert expected["total_timesteps"] == 16 and expected["backend"] == "gymnasium"
    with pytest.raises(ScnError, match="a toy cell takes a ToyConfig, got PPOConfig"):
        Cell("toy", "Toy-v0", "mlp-4", 1, 16, PPOConfig())
    with pytest.raises(ScnError, match=r"toy supports the backends gymnasium, not 'jax'"):
        Cell("toy", "Toy-v0", "mlp-4", 1, 16, backend="jax")
    with pytest.raises(ScnError, match="ToyConfig has no field"):
        toy(1, stepz=3)
    with pytest.raises(ScnError, match=r"ToyConfig\.steps must be at least 1"):
        toy(1, steps=0)
    with pytest.raises(ScnError, match="total_timesteps must be positive"):
        toy(1, budget=0)
    with pytest.raises(ScnError, match="checkpoint_every must be at least 1"):
        Cell("toy", "Toy-v0", "mlp-4", 1, 16, checkpoint_every=0)
    with pytest.raises(ScnError, match="malformed policy spec"):
        Cell("toy", "Toy-v0", "mlp-0", 1, 16)
    unregister("toy")
    with pytest.raises(ScnError, match=r"unknown algo 'toy': accepted: ppo, es"):
        toy(1)


def test_es_backends_and_old_manifest_cells():
    with pytest.raises(ScnError, match=r"es supports the backends gymnasium, jax, not 'envpool'"):
        Cell("es", "Hopper-v5", "scn-16", 1, 100, backend="envpool")
    assert Cell("es", "Hopper-v5", "scn-16", 1, 100, backend="jax").backend == "jax"
    old = {"algo": "ppo", "env_id": "Hopper-v5", "policy": "scn-16", "seed": 1,
           "total_timesteps": 100, "config": {"num_steps": 64}}
    c = Cell.from_json(old)
    assert c.backend == "gymnasium" and c.config.num_steps == 64
    assert Cell.from_json(c.to_json()) == c


# -- the inline executor -----------------------------------------------------------------------
def test_make_executor_inline():
    ex = make_executor("inline")
    assert isinstance(ex, InlineExecutor) and ex.slots == 1 and ex.running == 0
    assert make_executor("inline", 1).slots == 1
    with pytest.raises(ScnError, match="one run at a time"):
        make_executor("inline", 2)
    with pytest.raises(ScnError, match="needs the ray executor"):
        make_executor("inline", None, "auto")
    with pytest.raises(ScnError, match="accepted: local, ray, inline"):
        make_executor("remote")


def test_inline_executor_trains_a_trainer_registered_in_this_process(tmp_path):
    good, bad = toy(1), toy(2, fail_at=0)
    lines = []
    result = run_sweep(Sweep("s", (good, bad)), tmp_path, make_executor("inline"),
                       lines.append)
    assert result.done == 1
    assert result.failed == [(bad.run_dir, "scn: error: toy: iteration 0 fails")]
    summary = json.loads((tmp_path / good.run_dir / "summary.json").read_text())
    assert summary["algo"] == "toy" and summary["timesteps"] == 16 and summary["episodes"] == 2
    log = (tmp_path / (bad.run_dir + ".log")).read_text().splitlines()
    assert "inline scn train --env Toy-v0 --algo toy" in log[1]
    assert log[-1] == "scn: error: toy: iteration 0 fails"
    # the trainer wrote the config the cell expects: a second sweep skips the finished run and
    # resumes the failed one (which fails the same way)
    again = run_sweep(Sweep("s", (good, bad)), tmp_path, InlineExecutor(), lines.append)
    assert (again.skipped, again.resumed, again.done) == (1, 0, 0)
    assert again.failed == [(bad.run_dir, "scn: error: toy: iteration 0 fails")]
    assert not list(tmp_path.rglob("*.lock"))


# -- leftovers of killed sweeps and runs ---------------------------------------------------------
def test_stale_locks_and_temporary_files_are_cleaned(tmp_path):
    root = tmp_path / "runs"
    partial = toy(1)
    run = root / partial.run_dir
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(partial.expected_config()))
    (run / ".episodes.csv.abc123.tmp").write_text("half")
    (run / "checkpoints" / ".latest.ckpt.x1.tmp").write_text("half")
    stale = root / "Other-v0" / "toy" / "mlp-4" / "seed-9.lock"
    stale.parent.mkdir(parents=True)
    stale.write_text("12345 gone-host\n")
    held = RunLock.acquire(root / "Held-v0.lock")  # a live sweep's lock stays
    run_sweep(Sweep("t", (partial,)), root, FakeExecutor(), echo=lambda _: None)
    assert not stale.exists() and (root / "Held-v0.lock").exists()
    assert not list(run.rglob("*.tmp"))
    held.release()


def test_runs_dir_inside_a_run_directory_is_refused(tmp_path):
    run = tmp_path / "a-run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    executor = FakeExecutor()
    with pytest.raises(ScnError, match="inside the run directory"):
        run_sweep(Sweep("t", (toy(1),)), run / "sweep", executor, echo=lambda _: None)
    assert not (run / "sweep").exists() and executor.closed


# -- the dry run's preview -----------------------------------------------------------------------
def tree(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else None
            for p in sorted(root.rglob("*"))}


def test_preview_says_what_the_sweep_then_does_and_touches_nothing(tmp_path):
    root, archive = tmp_path / "runs", tmp_path / "archive"
    done, partial, foreign, killed, archived, held, new = (toy(s) for s in range(1, 8))
    finished_run(root, done)
    finished_run(root, partial, summary=False).joinpath("progress.csv").write_text(
        "iteration,timesteps\n1,8\n")
    (root / foreign.run_dir).mkdir(parents=True)
    (root / foreign.run_dir / "notes.txt").write_text("mine")
    (root / killed.run_dir / "checkpoints").mkdir(parents=True)  # killed before config.json
    finished_run(archive, archived)
    lock = RunLock.acquire(root / (held.run_dir + ".lock"))
    written = Evaluation("run", (done,))
    (root / written.output).parent.mkdir(parents=True)
    (root / written.output).write_text("{}")
    evals = (written, Evaluation("run", (done,), module="linear"), Evaluation("run", (new,)),
             Evaluation("run", (held,)), Evaluation("run", (archived,)))
    sweep = Sweep("s", (done, partial, foreign, killed, archived, held, new), evals)
    before = tree(tmp_path)
    since = (root / (held.run_dir + ".lock")).read_text().split()[3]
    try:
        runs, ev = preview_sweep(sweep, root, archive)
        assert tree(tmp_path) == before  # the empty checkpoints/ of the killed run is kept too
    finally:
        lock.release()
    assert [p.path for p in runs] == [c.run_dir for c in sweep.cells]
    assert [(p.action, p.detail) for p in runs] == [
        ("skip", "finished earlier"),
        ("resume", "logged 8 of 16 steps; resumes from its last checkpoint"),
        ("refuse", "holds files but no config.json: not a run directory; left as is"),
        ("start", ""),
        ("skip", f"in the archive {archive}"),
        ("busy", f"locked by pid {os.getpid()} on {socket.gethostname()} since {since}"),
        ("start", "")]
    assert [(p.path, p.action) for p in ev] == [
        (written.output, "skip"), (evals[1].output, "write"), (evals[2].output, "after training"),
        (evals[3].output, "blocked"), (evals[4].output, "write")]
    assert ev[3].detail == f"waits for {held.run_dir}"
    # what the sweep then does, run by run (busy is gone: the lock was released)
    lines: list[str] = []
    run_sweep(Sweep("s", sweep.cells), root, FakeExecutor(), lines.append, archive)
    said = {p.path: p.action for p in runs}
    did = {ln.split()[2]: ln.split()[1] for ln in lines if ln.startswith("[")}
    words = {"skip": "skipped", "resume": "resumed", "refuse": "failed", "start": "done"}
    assert {d: words.get(a, "done") for d, a in said.items()} == did


def test_preview_ignores_a_dead_holders_lock_and_refuses_a_root_inside_a_run(tmp_path):
    c = toy(1)
    lock_path = tmp_path / (c.run_dir + ".lock")
    lock_path.parent.mkdir(parents=True)
    lock_path.write_text(f"999999999 {socket.gethostname()} abc\n")  # a killed sweep's
    assert RunLock.live_holder(lock_path) is None
    assert [p.action for p in preview_sweep(Sweep("s", (c,)), tmp_path)[0]] == ["start"]
    lock_path.write_text("999999999 another-host abc\n")  # cannot be checked from here
    assert RunLock.live_holder(lock_path) == "pid 999999999 on another-host"
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ScnError, match="inside the run directory"):
        preview_sweep(Sweep("s", (c,)), tmp_path / "sweep")


def test_dry_run_prints_each_runs_action_and_the_sweep_its_counts(tmp_path, capsys,
                                                                  monkeypatch):
    root, archive = tmp_path / "runs", tmp_path / "archive"
    finished_run(archive, toy(1))
    finished_run(root, toy(2), summary=False)
    argv = ["sweep", "--algos", "toy", "--envs", "Toy-v0", "--policies", "mlp-4", "--seeds",
            "1", "2", "3", "--budget", "16", "--out", str(root), "--archive", str(archive),
            "--dry-run"]
    before = tree(tmp_path)
    main(argv)
    out = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in out[1:-1:3]] == ["skip", "resume", "start"]
    assert out[-1] == ("plan: 2 of 3 runs to train (1 to start, 1 to resume), 1 to skip (1 in "
                       "the archive), 0 busy, 0 refused")
    main([*argv, "--json"])
    plan = json.loads(capsys.readouterr().out)
    assert [r["action"] for r in plan["runs"]] == ["skip", "resume", "start"]
    assert tree(tmp_path) == before
    with pytest.raises(SystemExit) as err:  # a missing archive: exit 2 before anything else
        main([*argv[:-3], "--archive", str(tmp_path / "nowhere"), "--dry-run"])
    assert err.value.code == 2 and "--archive" in capsys.readouterr().err
    monkeypatch.setattr("scn.experiments.sets.check_envs", lambda *a: None)  # Toy-v0
    main([*argv[:-1], "--executor", "inline"])  # the sweep itself says its plan first
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == out[-1] and lines[-1].startswith("sweep sweep: 3 runs: 1 done, 1 resumed, "
                                                        "1 skipped")


# -- seeds of a JAX-env cell as one job ----------------------------------------------------------
class ToySeeds:
    """A multi-seed learner over ToyLearners (what PPOSeeds / ESSeeds are for JAX envs)."""

    def __init__(self, runs, cfg):
        self.learners = [ToyLearner(r, cfg) for r in runs]
        self.total_timesteps = runs[0].total_timesteps

    def done(self, i, iteration, timesteps):
        return self.learners[i].done(iteration, timesteps)

    def start(self):
        pass

    def iterate(self, iteration, active):
        return [lr.iterate(iteration) if a else None
                for lr, a in zip(self.learners, active, strict=True)]

    def state_dict(self, i):
        return self.learners[i].state_dict()

    def load_state_dicts(self, states):
        pass

    def save_policy(self, i, path, metadata):
        self.learners[i].save_policy(path, metadata)

    def summary_extra(self, i, iteration):
        return {}

    def close(self):
        pass


@pytest.fixture
def toy_jax():
    t = register(Trainer("toyjax", ToyJaxConfig, ToyLearner, backends=("jax",),
                         policy_family="ppo", make_multi_learner=ToySeeds))
    yield t
    unregister("toyjax")


@dataclass(frozen=True)
class ToyJaxConfig(ToyConfig):
    pass


def toy_jax_cell(seed: int, policy: str = "mlp-4") -> Cell:
    return Cell("toyjax", "Toy-v0", policy, seed, 16, None, backend="jax")


class GroupingExecutor(FakeExecutor):
    groups_seeds = True

    def wait(self):
        job, outcome = super().wait()
        for member in job.members:
            member.path.mkdir(parents=True, exist_ok=True)
            (member.path / "config.json").write_text(json.dumps(member.cell.expected_config()))
            (member.path / "summary.json").write_text(json.dumps(
                {"final_reward": 1.5, "average_episodic_reward": 0.5}))
        return job, outcome


def test_seeds_of_a_jax_cell_train_as_one_job(tmp_path, toy_jax):
    cells = (*(toy_jax_cell(s) for s in (1, 2, 3)), toy_jax_cell(1, "mlp-8"), toy(1))
    finished_run(tmp_path, toy_jax_cell(4))  # a finished seed is skipped, not grouped
    cells = (*cells, toy_jax_cell(4))
    ex, lines = GroupingExecutor(slots=2), []
    result = run_sweep(Sweep("s", cells), tmp_path, ex, lines.append)
    groups = [[j.cell.seed for j in job.jobs] for job in ex.submitted]
    assert groups == [[1, 2, 3], [1], [1]]
    assert [j.cell.policy for j in ex.submitted] == ["mlp-4", "mlp-8", "mlp-4"]
    lead = ex.submitted[0]
    args = lead.train_args()
    assert args[args.index("--seeds") + 1:][:3] == ["1", "2", "3"] and "--seed" not in args
    assert args[args.index("--out") + 1] == str(tmp_path / "Toy-v0/toyjax/mlp-4/seed-{seed}")
    assert (result.done, result.skipped) == (5, 1) and result.ok
    assert not list(tmp_path.rglob("*.lock"))
    # a plain executor (Ray) gets one job per seed
    ex = FakeExecutor(slots=2)
    run_sweep(Sweep("s2", cells[:3]), tmp_path / "b", ex, lambda _: None)
    assert [len(j.jobs) for j in ex.submitted] == [1, 1, 1]


def test_inline_executor_trains_a_seed_group(tmp_path, toy_jax):
    cells = tuple(toy_jax_cell(s) for s in (1, 2))
    result = run_sweep(Sweep("s", cells), tmp_path, InlineExecutor(), lambda _: None)
    assert result.done == 2
    for c in cells:
        summary = json.loads((tmp_path / c.run_dir / "summary.json").read_text())
        assert summary["seed"] == c.seed and summary["timesteps"] == 16
    member_log = (tmp_path / (cells[1].run_dir + ".log")).read_text()
    assert "trained with seed-1 (output in seed-1.log)" in member_log


def _predating(root: Path, c: Cell, summary: bool) -> None:
    """A run directory written before ToyConfig had ``fail_at``: the key is absent."""
    path = finished_run(root, c, summary=summary)
    doc = json.loads((path / "config.json").read_text())
    del doc["toy"]["fail_at"]
    (path / "config.json").write_text(json.dumps(doc))


def test_a_setting_added_since_a_run_matches_at_its_default_only(tmp_path):
    """A run (or an archived run) that predates a setting is resumed / skipped when the cell
    leaves that setting at its default, and refused when the cell sets it."""
    _predating(tmp_path / "runs", toy(1), summary=False)
    _predating(tmp_path / "archive", toy(2), summary=True)
    ex = FakeExecutor()
    result = run_sweep(Sweep("s", (toy(1), toy(2))), tmp_path / "runs", ex, lambda _: None,
                       archive=tmp_path / "archive")
    assert [j.resume for j in ex.submitted] == [True] and result.skipped == 1
    lines = []
    later = run_sweep(Sweep("s", (toy(1, fail_at=3), toy(2, fail_at=3))), tmp_path / "again",
                      FakeExecutor(), lines.append, archive=tmp_path / "archive")
    assert later.skipped == 0  # the archived run did not have fail_at 3
    _predating(tmp_path / "third", toy(3, fail_at=3), summary=False)
    third = run_sweep(Sweep("s", (toy(3, fail_at=3),)), tmp_path / "third", FakeExecutor(),
                      lines.append)
    assert third.failed and "other settings" in third.failed[0][1]
