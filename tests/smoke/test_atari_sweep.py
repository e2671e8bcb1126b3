"""One Atari cell, one config, whichever entry point trains or plans it: ``scn sweep`` (local and
inline executors), ``scn train``, ``scn experiment run atari`` and ``--dry-run`` (text and JSON)
all give Baselines' Atari settings with the flags given on top, with and without keyword
arguments in the id, so that a finished Atari sweep reruns as skips. Tiny budgets: one PPO
iteration of 32 steps per run (the CNN's compilation is the cost)."""

import dataclasses
import json

import pytest

from scn.cli import main
from scn.envs.ids import canonical_env_id
from scn.experiments.sweep import Cell
from scn.rundir import CONFIG, SUMMARY
from scn.trainers.base import config_record
from scn.trainers.ppo import ATARI_PPO

pytest.importorskip("ale_py")
ENVS = ("BreakoutNoFrameskip-v4", "BreakoutNoFrameskip-v4@repeat_action_probability=0.25")
TINY = {"num_envs": 1, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}
FLAGS = [x for k, v in TINY.items() for x in (f"--ppo.{k.replace('_', '-')}", str(v))]
WANT = dataclasses.replace(ATARI_PPO, **TINY)
RUN = ["--seed", "0", "--checkpoint-every", "1", *FLAGS]
GRID = ["--envs", *ENVS, "--seeds", "0", "--budget", "32", "--checkpoint-every", "1", *FLAGS]
SWEEP = ["sweep", "--algos", "ppo", "--policies", "cnn-scn-8", *GRID]
VOLATILE = ("scn_version", "git_commit", "environment", "resumed_environments")


def cell(env: str) -> Cell:
    return Cell("ppo", env, "cnn-scn-8", 0, 32, WANT, checkpoint_every=1)


def settings(run_dir) -> dict:
    """A run's ``config.json`` less the keys that name the code and its environment."""
    doc = json.loads((run_dir / CONFIG).read_text())
    return {k: v for k, v in doc.items() if k not in VOLATILE}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory, scn_cli):
    """The sweep of the two ids, trained by the local executor's ``scn train`` subprocesses."""
    out = tmp_path_factory.mktemp("atari-sweep") / "runs"
    res = scn_cli(*SWEEP, "--out", str(out), "--workers", "2", timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    return out


def test_the_local_executor_trains_baselines_atari_settings(local_sweep):
    for env in ENVS:
        run = local_sweep / cell(env).run_dir
        assert (run / SUMMARY).is_file()
        assert settings(run) == cell(env).expected_config()
        ppo = settings(run)["ppo"]
        assert ppo == json.loads(json.dumps(config_record(WANT)))
        assert (ppo["ent_coef"], ppo["norm_obs"], ppo["num_envs"]) == (0.01, False, 1)
    assert settings(local_sweep / cell(ENVS[1]).run_dir)["env_id"] == canonical_env_id(ENVS[1])


def test_rerunning_the_finished_sweep_skips_its_runs(local_sweep, scn_cli):
    runs = [local_sweep / cell(env).run_dir for env in ENVS]
    before = [((r / CONFIG).read_bytes(), (r / SUMMARY).read_bytes()) for r in runs]
    res = scn_cli(*SWEEP, "--out", str(local_sweep), "--workers", "2", timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "plan: 0 of 2 runs to train (0 to start, 0 to resume), 2 to skip" in res.stdout
    assert "2 runs: 0 done, 0 resumed, 2 skipped, 0 busy, 0 failed" in res.stdout
    assert [((r / CONFIG).read_bytes(), (r / SUMMARY).read_bytes()) for r in runs] == before


def test_dry_runs_plan_the_runs_the_sweep_trained(local_sweep, capsys):
    """``scn sweep`` and ``scn experiment run atari`` plan the finished runs as skips (their
    config.json is what the cells expect) and the runs they lack with the same settings."""
    main([*SWEEP, "--out", str(local_sweep), "--dry-run", "--json"])
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [r["action"] for r in runs] == ["skip", "skip"]
    main(["experiment", "run", "atari", *GRID, "--out", str(local_sweep), "--dry-run", "--json"])
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert {(r["policy"], r["action"]) for r in runs} == {
        ("cnn-scn-8", "skip"), ("cnn-mlp-512", "start"), ("cnn-mlp-8", "start")}
    assert len(runs) == 6
    assert {r["path"] for r in runs if r["action"] == "skip"} == {cell(e).run_dir for e in ENVS}
    assert all(Cell.from_json(r).config == WANT for r in runs)
    main(["experiment", "run", "atari", *GRID, "--out", str(local_sweep), "--dry-run"])
    text = capsys.readouterr().out
    record = " ".join(f"{k}={v}" for k, v in config_record(WANT).items())
    assert text.count("\nskip ") == 2 and text.count(f"    ppo: {record}\n") == 6


def test_scn_train_trains_and_resumes_the_same_runs(local_sweep, tmp_path, capsys):
    for i, env in enumerate(ENVS):
        fresh = tmp_path / f"run-{i}"
        main(["train", "--env", env, "--policy", "cnn-scn-8", "--total-timesteps", "32", *RUN,
              "--out", str(fresh), "--no-progress"])
        swept = local_sweep / cell(env).run_dir
        assert settings(fresh) == settings(swept)
        # the sweep's finished run is this command's run: --resume returns its summary
        summary = (swept / SUMMARY).read_bytes()
        main(["train", "--env", env, "--policy", "cnn-scn-8", "--total-timesteps", "32", *RUN,
              "--out", str(swept), "--resume", "--no-progress"])
        assert (swept / SUMMARY).read_bytes() == summary
    capsys.readouterr()


def test_the_inline_executor_trains_the_same_runs(local_sweep, tmp_path, capsys):
    out = tmp_path / "inline"
    main([*SWEEP, "--out", str(out), "--executor", "inline"])
    for env in ENVS:
        assert settings(out / cell(env).run_dir) == settings(local_sweep / cell(env).run_dir)
    capsys.readouterr()
    main([*SWEEP, "--out", str(out), "--dry-run", "--json"])
    assert [r["action"] for r in json.loads(capsys.readouterr().out)["runs"]] == ["skip", "skip"]
