"""Explicit overrides: a trainer flag given on the command line wins over an experiment set's
settings even when it equals the class default; flags of a trainer that does not run are refused;
``--dry-run`` shows every field of every planned run and trains nothing."""

import dataclasses
import json

import pytest
import tyro

from scn.cli import given_config_flags, main, run_config, train_cmd
from scn.envs.ids import canonical_env_id
from scn.trainers.base import config_record
from scn.trainers.ppo import ATARI_PPO, PPOConfig


def plan(capsys, *args):
    main(["experiment", "run", "driving", "--seeds", "1", "--dry-run", "--json", *args])
    return json.loads(capsys.readouterr().out)["runs"]


def configs(runs, algo):
    return [r["config"] for r in runs if r["algo"] == algo]


def test_driving_set_keeps_its_settings_without_flags(capsys):
    runs = plan(capsys)
    assert len(runs) == 8 and {r["backend"] for r in runs} == {"jax"}
    assert {c["ent_coef"] for c in configs(runs, "ppo")} == {0.03}
    assert {c["population"] for c in configs(runs, "es")} == {120}


def test_flags_equal_to_the_class_defaults_still_win(capsys, tmp_path):
    runs = plan(capsys, "--ppo.ent-coef", "0", "--es.population", "60", "--es.evaluator",
                "serial", "--out", str(tmp_path / "runs"))
    ppo, es = configs(runs, "ppo"), configs(runs, "es")
    assert {c["ent_coef"] for c in ppo} == {0.0}
    assert {c["num_envs"] for c in ppo} == {256}  # the set's other settings stay
    assert {(c["population"], c["evaluator"]) for c in es} == {(60, "serial")}
    assert not (tmp_path / "runs").exists()  # a dry run writes nothing


def test_dry_run_text_lists_every_field(capsys):
    main(["experiment", "run", "driving", "--seeds", "1", "--algos", "ppo", "--dry-run"])
    out = capsys.readouterr().out
    assert "dry run" in out and out.count("ppo: protocol=baselines-2019 num_envs=256 ") == 4
    assert "clip_reward=10.0" in out and "ent_coef=0.03" in out
    # the parts the protocol decides are shown as they will run, not as None
    assert out.count("anneal_lr=True") == 4 and "=None" not in out


TINY = ("--ppo.num-envs", "1", "--ppo.num-steps", "32", "--ppo.num-minibatches", "2")


@pytest.mark.parametrize("env", ["PongNoFrameskip-v4",
                                 "BreakoutNoFrameskip-v4@repeat_action_probability=0.25"])
def test_dry_runs_plan_an_atari_game_with_the_families_settings(env, capsys):
    """``scn sweep`` and ``scn experiment run`` (the Atari set, and a MuJoCo set given a game)
    plan one config for one game, in text and in JSON: Baselines' Atari settings, the flags
    given on top; never the class defaults or the MuJoCo sets' PPO."""
    want = dataclasses.replace(ATARI_PPO, num_envs=1, num_steps=32, num_minibatches=2)
    grid = ["--envs", env, "--seeds", "0", "--budget", "64", "--dry-run", *TINY]
    commands = [["sweep", "--algos", "ppo", "--policies", "cnn-scn-8", *grid],
                ["experiment", "run", "atari", *grid],
                ["experiment", "run", "scn-vs-mlp", "--algos", "ppo", *grid]]
    record = " ".join(f"{k}={v}" for k, v in config_record(want).items())
    for argv in commands:
        main([*argv, "--json"])
        runs = json.loads(capsys.readouterr().out)["runs"]
        assert runs and {r["env_id"] for r in runs} == {canonical_env_id(env)}
        assert all(PPOConfig(**r["config"]) == want for r in runs), argv
        main(argv)
        out = capsys.readouterr().out
        assert out.count(f"    ppo: {record}\n") == len(runs), argv


@pytest.mark.parametrize("env", ["Hopper-v5", "PongNoFrameskip-v4"])
def test_a_sweep_plans_what_scn_train_trains(env, capsys):
    """``scn sweep`` has no settings of its own: a cell gets what ``scn train`` with the same
    flags trains (the experiment sets' PPO, baselines-2018, is theirs alone)."""
    flags = ["--ppo.ent-coef", "0.02", *TINY]
    train = tyro.cli(train_cmd(), args=["--env", env, *flags])
    want = run_config("ppo", env, train.ppo, given_config_flags(flags))
    main(["sweep", "--envs", env, "--algos", "ppo", "--seeds", "1", "--budget", "64", *flags,
          "--dry-run", "--json"])
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert len(runs) == 2 and all(PPOConfig(**r["config"]) == want for r in runs)
    assert want.protocol == "baselines-2019" and want.ent_coef == 0.02


@pytest.mark.parametrize("argv", [
    ["experiment", "run", "driving", "--algos", "ppo", "--es.sigma", "0.2", "--dry-run"],
    ["sweep", "--envs", "Hopper-v5", "--algos", "es", "--ppo.learning-rate", "1", "--dry-run"],
    ["train", "--env", "Hopper-v5", "--algo", "es", "--ppo.ent-coef", "0.01"],
])
def test_flags_of_a_trainer_that_does_not_run_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as err:
        main(argv)
    assert err.value.code == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith("scn: error:") and "\n" not in line and "only" in line


def test_given_config_flags_forms():
    assert given_config_flags(["train", "--ppo.ent-coef=0", "--ppo.anneal-lr", "False",
                               "--es.num-workers", "3", "--ppo.learning_rate", "1e-3",
                               "--policy", "x"]) == {
        "ppo": frozenset({"ent_coef", "anneal_lr", "learning_rate"}),
        "es": frozenset({"num_workers"})}
