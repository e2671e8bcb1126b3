"""Bad input, refused: a battery of malformed ``scn`` invocations, one for every subcommand and
every way the input can be wrong.

Two tables, each row ``(argv, fragment)``:

* ``REFUSED``: the command refuses its input itself: exit code 2 and exactly one line on stderr,
  starting ``scn: error:`` and containing ``fragment``.
* ``PARSE_ERRORS``: tyro refuses the command line before any command runs (an unknown flag or
  subcommand, a value of the wrong type, an invalid choice, a missing argument): exit code 2 and
  no Python traceback. tyro prints its own usage report there, which takes several lines; that
  is accepted, so these rows only check the exit code, the absence of a traceback and
  ``fragment`` (a word of tyro's report).

Each row runs in-process (``scn.cli.main``) with the test's tmp dir as the working directory,
and afterwards nothing exists under it; a finished run and damaged copies of it (made once per
module, outside the tmp dirs) serve the eval / resume / render / report rows and must be byte-
and mtime-identical afterwards. Placeholders in an argv: ``{run}`` (the finished run),
``{file}`` (a plain file), ``{empty}`` (an empty directory), ``{noruns}`` (a directory of files
that are no runs), ``{unreadable}`` (a runs directory whose one run has a corrupt config.json),
and the damaged copies by name (``{summary_empty}``, ...: ``DAMAGED``). A row that is accepted
by mistake would train: the training loop and the sweep scheduler are replaced by a stub that
fails the row at once instead.

To add a case, add a row. The tests after the tables cover what needs more than a command
line: a read-only output directory, a full disk during training, a closed stdout.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from scn.cli import main

TRAIN = ["train", "--env", "Pendulum-v1", "--total-timesteps", "512", "--seed", "0",
         "--no-progress", "--ppo.num-steps", "256", "--ppo.num-minibatches", "4",
         "--ppo.update-epochs", "1"]
SWEEP = ["sweep", "--envs", "Pendulum-v1", "--seeds", "1", "--budget", "512",
         "--ppo.num-steps", "256", "--ppo.num-minibatches", "4", "--out", "out/sweep"]
EXPERIMENT = ["experiment", "run", "scn-vs-mlp", "--envs", "Pendulum-v1", "--seeds", "1",
              "--budget", "4096", "--out", "out/exp"]
RENDER = ["render", "--env", "scn/Merge-v1", "--random", "--max-steps", "3", "--out",
          "out/episode.gif"]
PARAMS = ["params", "--obs-dim", "3", "--act-dim", "1", "--policy"]
ACCEPTED = "accepted: mlp-W"


def train(*extra: str) -> list[str]:
    """``scn train`` with a tiny valid PPO run into ``out/run``, then ``extra`` (later flags
    win)."""
    return [*TRAIN, "--out", "out/run", *extra]


def train_acktr(*extra: str) -> list[str]:
    """``scn train --algo acktr`` with a valid ACKTR run into ``out/run``, then ``extra``."""
    return ["train", "--env", "Pendulum-v1", "--algo", "acktr", "--total-timesteps", "512",
            "--seed", "0", "--no-progress", "--out", "out/run", *extra]


def train_es(*extra: str) -> list[str]:
    """``scn train --algo es`` with a valid ES run into ``out/run``, then ``extra``."""
    return ["train", "--env", "Pendulum-v1", "--algo", "es", "--total-timesteps", "512",
            "--no-progress", "--out", "out/run", *extra]


def resume(target: str, *extra: str) -> list[str]:
    """``scn train --resume`` of ``target`` with the settings the finished run was trained with."""
    return [*TRAIN, "--out", target, "--resume", *extra]


REFUSED: list[tuple[list[str], str]] = [
    # -- train: the run spec
    (train("--total-timesteps", "0"), "total_timesteps must be positive"),
    (train("--total-timesteps", "-5"), "total_timesteps must be positive"),
    (train("--total-timesteps", "100"), "less than one PPO iteration"),
    (train("--total-timesteps", "255"), "less than one PPO iteration"),
    (train("--seed", "-1"), "seed must be non-negative"),
    (train("--checkpoint-every", "0"), "checkpoint_every must be at least 1"),
    (train("--checkpoint-every", "-3"), "checkpoint_every must be at least 1"),
    (train("--env", "HalfCheetahh-v5"), "did you mean HalfCheetah-v5"),
    (train("--env", ""), "unknown env id ''"),
    (train("--env", "Nope-v0"), "unknown env id 'Nope-v0'"),
    (train("--backend", "jax"), "JAX-native env"),
    (train("--ppo.init-out-gain", "-1"), "init_out_gain must be finite and non-negative"),
    # -- train: ACKTR (a backend it lacks, an action space its variant cannot drive, nonsense)
    (train_acktr("--backend", "envpool"), "supports backend gymnasium only"),
    (train_acktr("--backend", "jax"), "supports backend gymnasium only"),
    (train_acktr("--acktr.variant", "discrete"), "needs a Discrete action space"),
    (train_acktr("--env", "CartPole-v1", "--acktr.variant", "continuous"),
     "needs a Box action space"),
    (train_acktr("--env", "CartPole-v1", "--total-timesteps", "100"),
     "less than one ACKTR iteration"),
    (train_acktr("--policy", "cnn-scn-8"), "needs image observations"),
    (train_acktr("--acktr.desired-kl", "0"), "desired_kl must be finite and positive"),
    (train_acktr("--acktr.momentum", "1"), "momentum must be in [0, 1)"),
    (train_acktr("--acktr.step-size", "2"), "must lie within [step_size_min, step_size_max]"),
    (train_acktr("--acktr.vf-iters", "0"), "vf_iters must be an integer of at least 1"),
    (train_acktr("--acktr.step-size-factor", "0.5"), "step_size_factor must be greater than 1"),
    (train_acktr("--ppo.ent-coef", "0.1"), "--ppo.ent-coef set ppo settings"),
    (train("--algo", "foo"), "unknown algo 'foo'"),
    (train_es("--ppo.ent-coef", "0.1"), "--ppo.ent-coef set ppo settings"),
    # -- train: the policy spec
    (train("--policy", "scn-0"), "malformed policy spec 'scn-0'"),
    (train("--policy", "SCN-0"), "malformed policy spec 'SCN-0'"),
    (train("--policy", "foo"), "unknown policy spec 'foo'"),
    (train("--policy", ""), "unknown policy spec ''"),
    (train("--policy", "mlp-16x"), "malformed policy spec"),
    (train("--policy", "mlp--3"), "malformed policy spec"),
    (train("--policy", "scn-"), "needs a size"),
    (train("--policy", "loco-4x4"), "one size"),
    (train("--policy", "scn-99999999"), "at most 1000000"),
    (train("--policy", "cnn-scn-8"), "needs image observations"),
    # -- train: Atari (the paper's NoFrameskip-v4 games)
    (train("--env", "BrekoutNoFrameskip-v4", "--total-timesteps", "4096"),
     "unknown Atari game 'BrekoutNoFrameskip-v4'; did you mean BreakoutNoFrameskip-v4"),
    (train("--env", "HalfCheetah-v5", "--policy", "cnn-mlp-512"), "needs image observations"),
    (train("--env", "PongNoFrameskip-v4", "--policy", "mlp-64", "--ppo.num-envs", "1"),
     "need a CNN spec such as cnn-scn-8"),
    # -- train: PPO settings
    (train("--ppo.num-minibatches", "7"), "must divide"),
    (train("--ppo.num-minibatches", "0"), "num_minibatches must be an integer of at least 1"),
    (train("--ppo.num-envs", "0"), "num_envs must be an integer of at least 1"),
    (train("--ppo.num-steps", "0"), "num_steps must be an integer of at least 1"),
    (train("--ppo.linear-inputs", "4", "--policy", "scn-4"),
     "the linear stream's inputs must be 1..3 observation entries"),
    (train("--ppo.linear-inputs", "2", "--policy", "mlp-8"), "has no linear stream"),
    (train("--ppo.critic-inputs", "4"), "the critic's inputs must be 1..3 observation entries"),
    (train("--ppo.critic-inputs", "-1"), "critic_inputs must be an integer of at least 0"),
    (train("--ppo.update-epochs", "0"), "update_epochs must be an integer of at least 1"),
    (train("--ppo.learning-rate", "nan"), "learning_rate must be finite and positive"),
    (train("--ppo.learning-rate", "inf"), "learning_rate must be finite and positive"),
    (train("--ppo.learning-rate", "-1e-3"), "learning_rate must be finite and positive"),
    (train("--ppo.gamma", "1.5"), "gamma must be finite and in [0, 1]"),
    (train("--ppo.gae-lambda", "-0.1"), "gae_lambda must be finite and in [0, 1]"),
    (train("--ppo.clip-coef", "0"), "clip_coef must be finite and positive"),
    (train("--ppo.ent-coef", "-1"), "ent_coef must be finite and non-negative"),
    (train("--ppo.vf-coef", "nan"), "vf_coef must be finite and non-negative"),
    (train("--ppo.max-grad-norm", "0"), "max_grad_norm must be finite and positive"),
    (train("--ppo.adam-eps", "0"), "adam_eps must be finite and positive"),
    (train("--ppo.clip-obs", "-1"), "clip_obs must be finite and positive"),
    (train("--ppo.clip-reward", "inf"), "clip_reward must be finite and positive"),
    # -- train: ES settings
    (train_es("--es.population", "0"), "population must be an integer of at least"),
    (train_es("--es.population", "7"), "population must be even"),
    (train_es("--es.sigma", "nan"), "sigma must be finite and positive"),
    (train_es("--es.learning-rate", "0"), "learning_rate must be finite and positive"),
    (train_es("--es.episodes", "0"), "episodes must be an integer of at least 1"),
    (train_es("--es.num-workers", "0"), "num_workers must be an integer of at least"),
    # -- train: the run directory
    (train("--out", "{run}"), "already exists"),
    (train("--seeds", "1", "2"), "--out must contain {seed}"),
    (train("--seeds", "3", "3"), "--seeds must be distinct"),
    (train("--out", "{file}"), "already exists"),
    (train("--out", "{file}/run"), "a file is in the way"),
    (train("--out", "out/none", "--resume"), "it is not a run directory"),
    (resume("{run}", "--seed", "5"), "it was started with other settings"),
    (resume("{run}", "--total-timesteps", "1024"), "total_timesteps: 512 there, 1024 now"),
    (resume("{run}", "--ppo.update-epochs", "2"), "ppo.update_epochs: 1 there, 2 now"),
    (resume("{summary_empty}"), "summary.json is corrupt"),
    (resume("{summary_corrupt}"), "summary.json is corrupt"),
    (resume("{summary_list}"), "summary.json is corrupt"),
    (resume("{summary_binary}"), "summary.json is corrupt"),
    (resume("{summary_partial}"), "summary.json lacks"),
    (resume("{config_corrupt}"), "config.json is corrupt"),
    (resume("{checkpoint_corrupt}"), "corrupt or truncated"),
    (resume("{empty}"), "it is not a run directory"),
    # -- eval
    (["eval", "{run}", "--obs-noise", "nan"], "--obs-noise is a noise std"),
    (["eval", "{run}", "--obs-noise", "inf"], "--obs-noise is a noise std"),
    (["eval", "{run}", "--obs-noise", "-1"], "non-negative"),
    (["eval", "{run}", "--action-noise", "inf"], "--action-noise is a noise std"),
    (["eval", "{run}", "--action-noise", "nan"], "--action-noise is a noise std"),
    (["eval", "{run}", "--action-noise", "-0.5"], "non-negative"),
    (["eval", "{run}", "--episodes", "0"], "at least 1"),
    (["eval", "{run}", "--episodes", "-3"], "at least 1"),
    (["eval", "{run}", "--seed", "-1"], "--seed must be non-negative"),
    (["eval", "out/none"], "is not a run directory"),
    (["eval", "{file}"], "is not a run directory"),
    (["eval", "{empty}"], "is not a run directory"),
    (["eval", "{config_corrupt}"], "config.json is corrupt"),
    (["eval", "{config_list}"], "config.json is corrupt"),
    (["eval", "{config_binary}"], "config.json is corrupt"),
    (["eval", "{config_no_env}"], "it has no env_id"),
    (["eval", "{policy_garbage}"], "is not a valid scn policy file"),
    (["eval", "{policy_empty}"], "is not a valid scn policy file"),
    (["eval", "{unfinished}"], "has no policy.scn yet"),
    # -- params
    ([*PARAMS, "scn-"], "malformed policy spec 'scn-'"),
    ([*PARAMS, "scn-0"], "malformed policy spec"),
    ([*PARAMS, "mlp--3"], "malformed policy spec"),
    ([*PARAMS, "foo"], "unknown policy spec 'foo'"),
    ([*PARAMS, "scn-16", "bar"], "unknown policy spec 'bar'"),
    ([*PARAMS, "loco-0"], ACCEPTED),
    ([*PARAMS], "give at least one policy spec"),
    ([*PARAMS, "cnn-scn-8"], "needs image"),
    (["params", "--policy", "scn-8", "--obs-dim", "4", "84", "84", "--act-dim", "2"],
     "need a CNN spec"),
    (["params", "--policy", "scn-16", "--env", "HalfCheetahh-v5"], "did you mean HalfCheetah-v5"),
    (["params", "--policy", "scn-16", "--env", "Blackjack-v1"], "unsupported observation space"),
    (["params", "--policy", "scn-16", "--env", ""], "unknown env id"),
    (["params", "--policy", "scn-16"], "give --env ENV_ID"),
    (["params", "--policy", "scn-16", "--obs-dim", "3"], "--act-dim"),
    (["params", "--policy", "scn-16", "--obs-dim", "3", "--act-dim", "0"], "positive"),
    (["params", "--policy", "scn-16", "--obs-dim", "0", "--act-dim", "2"], "positive"),
    (["params", "--policy", "scn-16", "--obs-dim", "-1", "--act-dim", "2"], "positive"),
    (["params", "--policy", "scn-16", "--env", "Pendulum-v1", "--obs-dim", "3"], "not both"),
    # -- demo
    (["demo", "--seed", "-1", "--out", "out/demo"], "--seed must be non-negative"),
    (["demo", "--total-timesteps", "0", "--out", "out/demo"], "--total-timesteps must be positive"),
    (["demo", "--env", "Nope-v0", "--out", "out/demo"], "unknown env id 'Nope-v0'"),
    (["demo", "--env", "Pendulum-v1", "--total-timesteps", "100", "--out", "out/demo"],
     "less than one PPO iteration"),
    (["demo", "--env", "Pendulum-v1", "--total-timesteps", "4096", "--out", "{file}/demo"],
     "a file is in the way"),
    # -- sweep
    ([*SWEEP, "--seeds", "a"], "--seeds takes integers"),
    ([*SWEEP, "--seeds", "-1"], "seeds must be non-negative integers"),
    ([*SWEEP, "--seeds", ""], "empty grid: no seeds"),
    ([*SWEEP, "--envs", ""], "empty grid: no envs"),
    ([*SWEEP, "--envs", "Nope-v0"], "unknown env id 'Nope-v0'"),
    ([*SWEEP, "--algos", "foo"], "trains with ppo, es, acktr only"),
    ([*SWEEP, "--algos", ""], "empty grid: no algos"),
    ([*SWEEP, "--policies", "foo"], "unknown policy spec 'foo'"),
    ([*SWEEP, "--policies", ""], "empty grid: no policies"),
    ([*SWEEP, "--budget", "0"], "budget must be a positive number"),
    ([*SWEEP, "--budget", "100"], "less than one ppo iteration"),
    ([*SWEEP, "--workers", "0"], "workers must be at least 1"),
    ([*SWEEP, "--workers", "-2"], "workers must be at least 1"),
    ([*SWEEP, "--checkpoint-every", "0"], "checkpoint_every must be at least 1"),
    ([*SWEEP, "--ppo.gamma", "2"], "gamma must be finite and in [0, 1]"),
    ([*SWEEP, "--algos", "es", "--ppo.ent-coef", "0.1"], "the grid trains with es only"),
    ([*SWEEP, "--out", "{run}"], "is inside the run directory"),
    ([*SWEEP, "--out", "{file}"], "a file is in the way"),
    ([*SWEEP, "--out", "{sweep_corrupt}"], "sweep.json is corrupt"),
    ([*SWEEP, "--out", "{sweep_list}"], "not an scn sweep manifest"),
    ([*SWEEP, "--out", "{sweep_binary}"], "sweep.json is corrupt"),
    # -- experiment run (list takes no options: its bad inputs are parse errors)
    (["experiment", "run", "nope", "--out", "out/exp"], "unknown experiment 'nope'"),
    ([*EXPERIMENT, "--preset", "nope"], "has no preset 'nope'"),
    ([*EXPERIMENT, "--sizes", "0"], "sizes must be positive integers"),
    ([*EXPERIMENT, "--sizes", "a"], "--sizes takes integers"),
    ([*EXPERIMENT, "--budget", "0"], "budget must be a positive number"),
    ([*EXPERIMENT, "--budget", "100"], "less than one ppo iteration"),
    ([*EXPERIMENT, "--workers", "-1"], "workers must be at least 1"),
    ([*EXPERIMENT, "--seeds", "-1"], "seeds must be non-negative integers"),
    ([*EXPERIMENT, "--envs", "Nope-v0"], "unknown env id 'Nope-v0'"),
    ([*EXPERIMENT, "--algos", "foo"], "foo"),
    ([*EXPERIMENT, "--checkpoint-every", "0"], "checkpoint_every must be at least 1"),
    ([*EXPERIMENT, "--ppo.gamma", "2"], "gamma must be finite and in [0, 1]"),
    ([*EXPERIMENT, "--out", "{file}"], "a file is in the way"),
    (["experiment", "run", "robustness", "--sizes", "8", "--out", "out/exp"], "takes no --sizes"),
    (["experiment", "run", "atari", "--policies", "scn-0", "--out", "out/exp"],
     "malformed policy spec 'cnn-scn-0'"),
    (["experiment", "run", "scn-vs-mlp", "--policies", "scn-4", "--out", "out/exp"],
     "takes no --policies"),
    # -- report
    (["report", "out/none"], "does not exist or is not a directory"),
    (["report", "{run}", "--atari-tolerance", "1.5", "--out", "out/report"], "Atari tolerance"),
    (["report", "{file}"], "does not exist or is not a directory"),
    (["report", "{empty}", "--out", "out/report"], "holds no run directory"),
    (["report", "{noruns}", "--out", "out/report"], "holds no run directory"),
    (["report", "{unreadable}", "--out", "out/report"], "1 unreadable"),
    (["report", "{run}", "--out", "{run}"], "needs its own folder"),
    (["report", "{run}", "--out", "{file}/report"], "a file is in the way"),
    # -- bench env
    (["bench", "env", "--env", "Nope-v0"], "unknown env id 'Nope-v0'"),
    (["bench", "env", "--env", ""], "unknown env id ''"),
    (["bench", "env", "--env", "Pendulum-v1", "--num-envs", "0"], "must be at least 1"),
    (["bench", "env", "--env", "Pendulum-v1", "--num-envs", "-1"], "must be at least 1"),
    (["bench", "env", "--env", "Pendulum-v1", "--steps", "0"], "must be at least 1"),
    (["bench", "env", "--env", "Pendulum-v1", "--seed", "-1"], "--seed must be non-negative"),
    (["bench", "env", "--env", "Pendulum-v1", "--backend", "jax"], "JAX-native env"),
    # -- bench policy
    (["bench", "policy", "--policy", "foo"], "unknown policy spec 'foo'"),
    (["bench", "policy", "--policy", "cnn-scn-8"], "needs image observations"),
    (["bench", "policy", "--algo", "es", "--policy", "loco-0"], ACCEPTED),
    (["bench", "policy", "--obs-dim", "0"], "--obs-dim and --act-dim must be positive"),
    (["bench", "policy", "--act-dim", "-1"], "--obs-dim and --act-dim must be positive"),
    (["bench", "policy", "--batch", "0"], "must be at least 1"),
    (["bench", "policy", "--repeats", "0"], "must be at least 1"),
    # -- render
    (["render", "{run}", "--out", "out/episode.gif"], "draws the driving envs"),
    (["render", "--env", "PongNoFrameskip-v5", "--random", "--out", "out/episode.gif"],
     "draws the driving envs"),
    (["render", "--env", "PangNoFrameskip-v4", "--random", "--out", "out/episode.gif"],
     "unknown Atari game"),
    (["render", "out/none", "--out", "out/episode.gif"], "is not a run directory"),
    (["render", "{run}", "--random", "--out", "out/episode.gif"], "not both"),
    (["render", "--out", "out/episode.gif"], "give RUN_DIR"),
    (["render", "--random", "--out", "out/episode.gif"], "random actions need an env id"),
    ([*RENDER, "--out", "out/episode.txt"], "must end in .gif, .mp4 or .png"),
    ([*RENDER, "--fps", "0"], "fps must be in (0, 120]"),
    ([*RENDER, "--seconds", "0"], "seconds must be positive"),
    ([*RENDER, "--size", "8", "8"], "size is WIDTH HEIGHT"),
    (train("--capture-video", "-1"), "--capture-video takes a number of iterations"),
    (train("--capture-video", "2"), "scn render draws the driving envs"),
    ([*RENDER, "--max-steps", "0"], "max_steps must be at least 1"),
    ([*RENDER, "--seed", "-2"], "--seed must be non-negative"),
    ([*RENDER, "--env", "Nope-v0"], "draws the driving envs"),
    ([*RENDER, "--out", "{file}/episode.gif"], "a file is in the way"),
    # -- the Roboschool family (the Atlas model's cache: test_atlas_assets_missing_or_corrupt)
    (train("--env", "HoperBulletEnv-v0"), "did you mean HopperBulletEnv-v0"),
    (train("--env", "scn/AtlasForwardWalkBulletEnv-v1"), "did you mean scn/AtlasForwardWalk"),
    (train_es("--env", "Walker2dBulletEnv-v0"), "did you mean Walker2DBulletEnv-v0"),
    (["bench", "env", "--env", "HoperBulletEnv-v0"], "did you mean HopperBulletEnv-v0"),
    ([*EXPERIMENT[:3], "--envs", "roboschol", *EXPERIMENT[5:]], "unknown env id 'roboschol'"),
]

PARSE_ERRORS: list[tuple[list[str], str]] = [
    ([], "Missing subcommand"),
    (["frobnicate"], "Unrecognized"),
    (["train"], "--env"),
    (train("--nope"), "Unrecognized"),
    (train("--ppo.nope", "1"), "Unrecognized"),
    (train("--seed", "abc"), "abc"),
    (train("--seed", "1.5"), "1.5"),
    (train("--total-timesteps", "1e6"), "1e6"),
    (train("--backend", "foo"), "Invalid choice"),
    (train("--ppo.gamma", "abc"), "abc"),
    (train_es("--es.evaluator", "foo"), "Invalid choice"),
    (["eval"], "Required options"),
    (["eval", "{run}", "--module", "foo"], "Invalid choice"),
    (["eval", "{run}", "--episodes", "1.5"], "1.5"),
    (["eval", "{run}", "--obs-noise", "abc"], "abc"),
    (["params", "--policy", "scn-16", "--algo", "foo"], "Invalid choice"),
    (["params", "--policy", "scn-16", "--obs-dim", "3", "--act-dim", "x"], "x"),
    (["demo", "--seed", "x"], "x"),
    (["sweep"], "--envs"),
    ([*SWEEP, "--executor", "foo"], "Invalid choice"),
    ([*SWEEP, "--budget", "lots"], "lots"),
    (["experiment"], "Missing subcommand"),
    (["experiment", "run"], "Required options"),
    (["experiment", "list", "--foo"], "Unrecognized"),
    (["experiment", "list", "extra"], "Unrecognized"),
    (["report"], "Required options"),
    (["bench"], "Missing subcommand"),
    (["bench", "env"], "--env"),
    (["bench", "env", "--env", "Pendulum-v1", "--backend", "foo"], "Invalid choice"),
    (["bench", "policy", "--algo", "acktr"], "Invalid choice"),
    (["render", "--seed", "x"], "x"),
    (["assets"], "Required"),
    (["assets", "fetch"], "Required"),
    (["assets", "fetch", "atlas"], "Invalid choice"),
    (["assets", "get", "roboschool"], "Invalid choice"),
]

# damaged copies of the finished run: name -> (file, new content); None removes the file
DAMAGED: dict[str, list[tuple[str, bytes | None]]] = {
    "summary_empty": [("summary.json", b"")],
    "summary_corrupt": [("summary.json", b"{")],
    "summary_list": [("summary.json", b"[1]")],
    "summary_binary": [("summary.json", b"\xff\xfe")],
    "summary_partial": [("summary.json", b'{"algo": "ppo"}')],
    "config_corrupt": [("config.json", b"{")],
    "config_list": [("config.json", b"[]")],
    "config_binary": [("config.json", b"\xff\xfe")],
    "config_no_env": [("config.json", b"{}")],
    "policy_garbage": [("policy.scn", b"garbage")],
    "policy_empty": [("policy.scn", b"")],
    "unfinished": [("summary.json", None), ("policy.scn", None)],
    "checkpoint_corrupt": [("summary.json", None), ("policy.scn", None),
                           ("checkpoints/latest.ckpt", b"not msgpack"),
                           ("checkpoints/final.ckpt", b"not msgpack")],
}


def test_the_battery_is_large():
    assert len(REFUSED) + len(PARSE_ERRORS) >= 100
    commands = {" ".join(a[:2]) if a[0] in ("experiment", "bench") else a[0]
                for a, _ in REFUSED + PARSE_ERRORS if a}
    assert commands >= {"train", "eval", "params", "demo", "sweep", "experiment run",
                        "experiment list", "report", "bench env", "bench policy", "render"}


class _WouldTrain(BaseException):
    """Raised instead of training: an invocation that should be refused got that far."""


def _snapshot(root: Path) -> dict[str, tuple[int, bytes]]:
    """Every file below ``root``: its mtime and a hash of its bytes."""
    return {p.relative_to(root).as_posix(): (p.stat().st_mtime_ns,
                                             hashlib.sha256(p.read_bytes()).digest())
            for p in sorted(root.rglob("*")) if p.is_file()}


def _damage(src: Path, dst: Path, edits: list[tuple[str, bytes | None]]) -> None:
    shutil.copytree(src, dst)
    for name, content in edits:
        if content is None:
            (dst / name).unlink()
        else:
            (dst / name).write_bytes(content)


def _run_scn(argv: list[str], capsys) -> tuple[int, str, str]:
    """``scn ARGV`` in-process: ``(exit code, stdout, stderr)``."""
    capsys.readouterr()
    try:
        main(argv)
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory):
    """The finished run and what the rows refer to, made once: ``(placeholders, root)``."""
    root = tmp_path_factory.mktemp("bad-input-fixtures")
    run = root / "run"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SCN_COMPILATION_CACHE", "0")
        main([*TRAIN, "--out", str(run)])
    assert (run / "summary.json").is_file()
    paths = {"run": run, "file": root / "a-file", "empty": root / "empty",
             "noruns": root / "noruns", "unreadable": root / "unreadable"}
    paths["file"].write_text("not a directory\n")
    paths["empty"].mkdir()
    (paths["noruns"] / "notes").mkdir(parents=True)
    (paths["noruns"] / "notes" / "todo.txt").write_text("train something\n")
    (paths["unreadable"] / "Pendulum-v1" / "ppo" / "scn-16" / "seed-1").mkdir(parents=True)
    (paths["unreadable"] / "Pendulum-v1" / "ppo" / "scn-16" / "seed-1" / "config.json"
     ).write_text("{")
    for name, edits in DAMAGED.items():
        paths[name] = root / "damaged" / name
        _damage(run, paths[name], edits)
    for name, content in (("sweep_corrupt", b"{"), ("sweep_list", b"[]"),
                          ("sweep_binary", b"\xff\xfe")):
        paths[name] = root / "sweeps" / name
        paths[name].mkdir(parents=True)
        (paths[name] / "sweep.json").write_bytes(content)
    return {k: str(v) for k, v in paths.items()}, root


@pytest.fixture
def guarded(fixtures, tmp_path, monkeypatch):
    """In the test's empty tmp dir, with training replaced by ``_WouldTrain``; afterwards checks
    that nothing was created there and nothing changed in the fixtures."""
    import scn.experiments.sweep.scheduler as scheduler
    import scn.trainers.base as base

    def would_train(*args, **kwargs):
        raise _WouldTrain("this invocation got as far as training")

    monkeypatch.setattr(base, "_run", would_train)
    monkeypatch.setattr(scheduler.Scheduler, "run", would_train)
    monkeypatch.setenv("SCN_COMPILATION_CACHE", "0")
    monkeypatch.chdir(tmp_path)
    paths, root = fixtures
    before = _snapshot(root)
    yield paths
    assert [p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*")] == [], \
        "the refused invocation created files"
    assert _snapshot(root) == before, "the refused invocation changed a pre-existing run"


def _fill(argv: list[str], paths: dict[str, str]) -> list[str]:
    return [a.format(**paths) for a in argv]


def _case_id(case: tuple[list[str], str]) -> str:
    argv = case[0]
    if not argv:
        return "(no arguments)"
    head = 2 if argv[0] in ("experiment", "bench") else 1
    return " ".join([*argv[:head], "..", *argv[head:][-4:]])


@pytest.mark.parametrize("case", REFUSED, ids=_case_id)
def test_refused_with_one_line(case, guarded, capsys):
    argv, fragment = case
    code, out, err = _run_scn(_fill(argv, guarded), capsys)
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("scn: error: "), err
    assert fragment in lines[0], err
    assert "Traceback" not in out + err


@pytest.mark.parametrize("case", PARSE_ERRORS, ids=_case_id)
def test_parse_error_without_traceback(case, guarded, capsys):
    argv, fragment = case
    code, out, err = _run_scn(_fill(argv, guarded), capsys)
    assert code == 2, err
    assert "Traceback" not in out + err
    assert fragment in err, err


# -- what needs more than a command line ------------------------------------------------------
def _refuse_writes_below(monkeypatch, ro: Path, err: int = errno.EACCES) -> None:
    """Make ``ro`` behave as a directory nobody may write in, also for root (as the tests may
    run): creating a directory below it raises PermissionError, as the OS would."""
    real = Path.mkdir

    def mkdir(self, *args, **kwargs):
        if Path(self).absolute().is_relative_to(ro.absolute()) and \
                Path(self).absolute() != ro.absolute():
            raise PermissionError(err, os.strerror(err), str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)


@pytest.mark.parametrize("err", [errno.EACCES, errno.EROFS])
def test_read_only_output_directory(err, guarded, tmp_path, monkeypatch, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    _refuse_writes_below(monkeypatch, ro, err)
    for argv, fragment in ((train("--out", "ro/run"), "cannot create the run directory ro/run"),
                           (["report", guarded["run"], "--out", "ro/report"], "ro/report:")):
        code, _, stderr = _run_scn(argv, capsys)
        assert code == 2, stderr
        lines = stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("scn: error: "), stderr
        assert fragment in lines[0] and os.strerror(err) in lines[0], stderr
        assert "choose" in lines[0], stderr  # says what to do
    ro.rmdir()


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="permissions do not bind root")
def test_read_only_output_directory_for_real(guarded, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        code, _, stderr = _run_scn(train("--out", "ro/run"), capsys)
        assert code == 2 and stderr.count("\n") == 1, stderr
        assert "Permission denied" in stderr and "ro/run" in stderr
        code, _, stderr = _run_scn(["report", guarded["run"], "--out", "ro/report"], capsys)
        assert code == 2 and stderr.count("\n") == 1 and "Permission denied" in stderr, stderr
    finally:
        ro.chmod(0o755)
        ro.rmdir()


def test_full_disk_during_training_keeps_the_last_checkpoint(fixtures, tmp_path, monkeypatch,
                                                             capsys):
    """ENOSPC at the second checkpoint: one line that says how to go on; the run directory keeps
    its first checkpoint, and --resume then finishes the run."""
    from flax import serialization

    from scn.rundir import RunDir

    monkeypatch.setenv("SCN_COMPILATION_CACHE", "0")
    out = tmp_path / "run"
    real, calls = RunDir.save_checkpoint, []

    def save_checkpoint(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(RunDir, "save_checkpoint", save_checkpoint)
    argv = [*TRAIN, "--out", str(out), "--checkpoint-every", "1"]
    code, _, err = _run_scn(argv, capsys)
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("scn: error: "), err
    assert str(out) in lines[0] and "No space left on device" in lines[0], err
    assert "free some disk space" in lines[0] and "--resume" in lines[0], err
    doc = serialization.msgpack_restore((out / "checkpoints" / "latest.ckpt").read_bytes())
    assert doc["timesteps"] == 256 and not (out / "summary.json").exists()

    monkeypatch.setattr(RunDir, "save_checkpoint", real)
    code, _, err = _run_scn([*argv, "--resume"], capsys)
    assert code == 0, err
    finished = fixtures[1] / "run"
    assert (out / "summary.json").is_file()
    episodes = (out / "episodes.csv").read_text().splitlines()
    assert len(episodes) == len((finished / "episodes.csv").read_text().splitlines())


def test_full_disk_while_writing_a_report(fixtures, tmp_path, monkeypatch, capsys):
    """A write error that names no file: the line says what was being written."""
    import scn.experiments.report as report

    def write_csv(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(report, "write_csv", write_csv)
    code, _, err = _run_scn(["report", fixtures[0]["run"], "--out", str(tmp_path / "r")], capsys)
    assert code == 2, err
    assert err.splitlines() == [f"scn: error: writing the report to {tmp_path / 'r'}: No space "
                                "left on device (ENOSPC); free some disk space, then rerun"]


def test_closed_stdout_ends_quietly(tmp_path):
    """``scn --help | head -1``: the reader goes away; no traceback, no message."""
    env = {**os.environ, "SCN_COMPILATION_CACHE": "0"}
    for args in (["--help"], ["experiment", "list"]):
        proc = subprocess.Popen([sys.executable, "-m", "scn.cli", *args], cwd=tmp_path, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        proc.stdout.close()  # before the first write: every write finds the pipe broken
        err = proc.stderr.read()
        proc.wait(timeout=120)
        assert err == "", err
        assert proc.returncode in (0, 141), proc.returncode
    assert list(tmp_path.iterdir()) == []


ATLAS = "scn/AtlasForwardWalkBulletEnv-v0"


@pytest.fixture(scope="module")
def asset_caches(tmp_path_factory):
    """Asset caches outside the tests' tmp dirs: an empty one, and ones whose Atlas URDF is
    missing, empty or garbled."""
    from scn.envs.pybullet.assets import ATLAS_URDF, model_dir

    root = tmp_path_factory.mktemp("asset-caches")
    caches = {"empty": root / "empty"}
    caches["empty"].mkdir()
    for name, content in (("no_urdf", None), ("empty_urdf", b""),
                          ("garbled_urdf", b"\x89PNG\r\n\x1a\n\x00\x00")):
        caches[name] = root / name
        urdf = model_dir(caches[name]) / ATLAS_URDF
        urdf.parent.mkdir(parents=True)
        if content is not None:
            urdf.write_bytes(content)
    return caches


@pytest.mark.parametrize("cache", ["empty", "no_urdf", "empty_urdf", "garbled_urdf"])
@pytest.mark.parametrize("argv", [
    train("--env", ATLAS),
    train_es("--env", ATLAS),
    ["bench", "env", "--env", ATLAS, "--steps", "5"],
    [*EXPERIMENT[:3], "--envs", "roboschool", *EXPERIMENT[5:]],
    [*SWEEP[:1], "--envs", "HopperBulletEnv-v0", ATLAS, *SWEEP[3:]],
], ids=lambda a: " ".join(a[:2]) if isinstance(a, list) else a)
def test_atlas_assets_missing_or_corrupt(argv, cache, asset_caches, guarded, monkeypatch,
                                         capsys):
    """The Atlas env without its model, or with a broken cache: one line naming the command that
    fetches it, before anything is written."""
    monkeypatch.setenv("SCN_ASSETS_DIR", str(asset_caches[cache]))
    code, out, err = _run_scn(argv, capsys)
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("scn: error: "), err
    assert "scn assets fetch roboschool" in lines[0], err
    assert ("corrupt" in lines[0]) == (cache in ("empty_urdf", "garbled_urdf")), err
    assert "Traceback" not in out + err


def test_assets_fetch_into_an_unusable_cache(guarded, monkeypatch, capsys):
    """A cache path below a file: one line naming it, and no download is attempted."""
    import scn.envs.pybullet.assets as assets

    def no_download(dest):
        raise AssertionError("downloaded before checking the cache folder")

    monkeypatch.setattr(assets, "download_wheel", no_download)
    monkeypatch.setenv("SCN_ASSETS_DIR", f"{guarded['file']}/cache")
    code, _, err = _run_scn(["assets", "fetch", "roboschool"], capsys)
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("scn: error: ") and "a-file" in lines[0], err
