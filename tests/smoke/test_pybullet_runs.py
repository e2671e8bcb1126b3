"""The Roboschool family through the CLI: PPO and ES training (ES also with worker processes),
evaluation, the bare env benchmark, a SIGKILLed PPO run resuming exactly."""

from __future__ import annotations

import json

import pytest

from scn.cli import main
from scn.envs.pybullet import ATLAS_ID

PPO_TINY = ["--ppo.num-steps", "256", "--ppo.num-minibatches", "4", "--ppo.update-epochs", "1"]


def _scn(argv, capsys) -> str:
    capsys.readouterr()
    main(argv)
    return capsys.readouterr().out


@pytest.mark.parametrize("env_id", ["HopperBulletEnv-v0", ATLAS_ID])
def test_ppo_train_and_eval(env_id, roboschool_assets, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SCN_COMPILATION_CACHE", "0")
    out = tmp_path / "run"
    _scn(["train", "--env", env_id, "--policy", "scn-4", "--seed", "1", "--total-timesteps",
          "512", "--no-progress", "--out", str(out), *PPO_TINY], capsys)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timesteps"] == 512 and summary["episodes"] >= 1
    res = json.loads(_scn(["eval", str(out), "--episodes", "2", "--json"], capsys))
    assert len(res["returns"]) == 2 and all(isinstance(r, float) for r in res["returns"])


@pytest.mark.parametrize("evaluator", ["serial", pytest.param("process", marks=pytest.mark.slow)])
def test_es_train(evaluator, roboschool_assets, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SCN_COMPILATION_CACHE", "0")
    out = tmp_path / "run"
    _scn(["train", "--algo", "es", "--env", ATLAS_ID, "--policy", "linear", "--seed", "1",
          "--total-timesteps", "600", "--no-progress", "--out", str(out), "--es.population", "4",
          "--es.evaluator", evaluator, "--es.num-workers", "2"], capsys)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timesteps"] >= 600 and summary["generations"] >= 1


def test_bench_env(roboschool_assets, capsys):
    for env_id in ("HopperBulletEnv-v0", ATLAS_ID):
        r = json.loads(_scn(["bench", "env", "--env", env_id, "--steps", "50", "--json"],
                            capsys))
        assert r["env_id"] == env_id and r["steps"] == 50 and r["steps_per_second"] > 0


def test_killed_run_resumes_exactly(roboschool_assets, tmp_path, scn_cli, sigkill_after_rows):
    """Resumption rebuilds the PyBullet state by replaying the episode's actions from its seed."""
    args = ["train", "--env", "HopperBulletEnv-v0", "--policy", "scn-4", "--seed", "2",
            "--total-timesteps", "1536", "--no-progress", "--checkpoint-every", "1", *PPO_TINY]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert scn_cli(*args, "--out", str(whole)).returncode == 0
    import sys

    sigkill_after_rows([sys.executable, "-m", "scn.cli", *args, "--out", str(cut)], cut, 2)
    r = scn_cli(*args, "--out", str(cut), "--resume")
    assert r.returncode == 0, r.stderr
    assert (cut / "episodes.csv").read_bytes() == (whole / "episodes.csv").read_bytes()
    assert (cut / "policy.scn").read_bytes() == (whole / "policy.scn").read_bytes()


def test_sweep_inline(roboschool_assets, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SCN_COMPILATION_CACHE", "0")
    out = tmp_path / "sweep"
    _scn(["sweep", "--envs", "HopperBulletEnv-v0", ATLAS_ID, "--policies", "scn-4", "--seeds",
          "1", "--budget", "256", "--executor", "inline", *PPO_TINY[:4],
          "--out", str(out)], capsys)
    for env_dir in ("HopperBulletEnv-v0", "scn_AtlasForwardWalkBulletEnv-v0"):
        summary = json.loads((out / env_dir / "ppo" / "scn-4" / "seed-1" / "summary.json")
                             .read_text())
        assert summary["timesteps"] == 256
