"""PPO run directories: determinism, SIGKILL + resume, refusals, corrupt checkpoints, NaN, eval."""

import csv
import json
import shutil
import sys
from pathlib import Path

import gymnasium as gym
import jax
import numpy as np
import pytest
from flax import serialization

from scn.errors import ScnError
from scn.evaluate import evaluate, load_run
from scn.policies import read_policy_file
from scn.trainers import RunSpec, train
from scn.trainers.ppo import PPOConfig

SMALL = PPOConfig(num_steps=256, num_minibatches=4, update_epochs=2)
TIMING = ("wall_time_s", "steps_per_second")




def train_args(out, steps=2048, extra=()):
    return ["train", "--env", "Hopper-v5", "--policy", "scn-16", "--seed", "3",
            "--total-timesteps", str(steps), "--out", str(out), "--checkpoint-every", "1",
            "--ppo.num-steps", "256", "--ppo.num-minibatches", "4", "--ppo.update-epochs", "2",
            "--no-progress", *extra]


def untimed(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING}


def progress_rows(path: Path) -> list[dict]:
    with open(path / "progress.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in ("sps", "wall_s")}
                for row in csv.DictReader(f)]


def policy_arrays(path: Path) -> list[np.ndarray]:
    import jax

    return jax.tree.leaves(read_policy_file(path / "policy.scn")[1])


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory, scn_cli):
    out = tmp_path_factory.mktemp("ref") / "run"
    res = scn_cli(*train_args(out))
    assert res.returncode == 0, res.stderr
    return out


def test_run_directory_contents(reference_run):
    names = {p.name for p in reference_run.iterdir()}
    assert {"config.json", "progress.csv", "episodes.csv", "checkpoints", "policy.scn",
            "summary.json"} <= names
    assert any(n.startswith("events.out.tfevents") for n in names)
    assert {p.name for p in (reference_run / "checkpoints").iterdir()} == {
        "latest.ckpt", "latest-1.ckpt", "latest-2.ckpt", "final.ckpt"}
    config = json.loads((reference_run / "config.json").read_text())
    assert config["env_id"] == "Hopper-v5" and config["ppo"]["num_steps"] == 256
    assert "scn_version" in config and "git_commit" in config
    summary = json.loads((reference_run / "summary.json").read_text())
    with open(reference_run / "episodes.csv", newline="") as f:
        episodes = list(csv.DictReader(f))
    returns = [float(e["return"]) for e in episodes]
    assert summary["episodes"] == len(episodes) > 10
    assert summary["average_episodic_reward"] == pytest.approx(np.mean(returns))
    assert summary["final_reward"] == pytest.approx(np.mean(returns[-100:]))
    assert summary["timesteps"] == 2048 and summary["status"] == "finished"
    steps = [int(e["timesteps"]) for e in episodes]
    assert steps == sorted(steps) and steps[-1] <= 2048
    assert len(progress_rows(reference_run)) == 8


def test_same_seed_same_episodes(reference_run, tmp_path):
    out = tmp_path / "again"
    train(RunSpec("Hopper-v5", "scn-16", 3, 2048, checkpoint_every=1), SMALL, str(out))
    assert (out / "episodes.csv").read_bytes() == (reference_run / "episodes.csv").read_bytes()
    other = tmp_path / "other-seed"
    train(RunSpec("Hopper-v5", "scn-16", 4, 2048, checkpoint_every=1), SMALL, str(other))
    assert (other / "episodes.csv").read_bytes() != (reference_run / "episodes.csv").read_bytes()


def test_sigkill_then_resume_is_identical(reference_run, tmp_path, scn_cli, sigkill_after_rows):
    out = tmp_path / "killed"
    sigkill_after_rows([sys.executable, "-m", "scn.cli", *train_args(out)], out, rows=3)
    res = scn_cli(*train_args(out, extra=("--resume",)))
    assert res.returncode == 0, res.stderr
    for a, b in zip(policy_arrays(out), policy_arrays(reference_run), strict=True):
        np.testing.assert_array_equal(a, b)
    # the bytes too: the observation normaliser's statistics resume bit for bit
    assert (out / "policy.scn").read_bytes() == (reference_run / "policy.scn").read_bytes()
    assert (out / "episodes.csv").read_bytes() == (reference_run / "episodes.csv").read_bytes()
    assert progress_rows(out) == progress_rows(reference_run)
    s_out = json.loads((out / "summary.json").read_text())
    s_ref = json.loads((reference_run / "summary.json").read_text())
    assert untimed(s_out) == untimed(s_ref)


def test_sigkill_then_resume_is_identical_under_the_paper_era_protocol(tmp_path, scn_cli,
                                                                       sigkill_after_rows):
    """baselines-2018 carries the running return over episode ends and sends raw actions,
    which the resumed run replays: still bit for bit."""
    paper = ("--ppo.protocol", "baselines-2018")
    ref, out = tmp_path / "ref", tmp_path / "killed"
    res = scn_cli(*train_args(ref, extra=paper))
    assert res.returncode == 0, res.stderr
    assert json.loads((ref / "config.json").read_text())["ppo"]["reset_return"] is False
    sigkill_after_rows([sys.executable, "-m", "scn.cli", *train_args(out, extra=paper)], out,
                       rows=3)
    res = scn_cli(*train_args(out, extra=(*paper, "--resume")))
    assert res.returncode == 0, res.stderr
    assert (out / "policy.scn").read_bytes() == (ref / "policy.scn").read_bytes()
    assert (out / "episodes.csv").read_bytes() == (ref / "episodes.csv").read_bytes()
    assert progress_rows(out) == progress_rows(ref)
    # and resuming it under the other protocol is refused
    res = scn_cli(*train_args(out, extra=("--resume",)))
    assert res.returncode == 2 and "protocol" in res.stderr


def test_existing_directory_is_refused(reference_run, scn_cli):
    before = {p.name: p.stat().st_mtime_ns for p in reference_run.iterdir()}
    res = scn_cli(*train_args(reference_run))
    assert res.returncode == 2
    assert "already exists; resume it (scn train --resume)" in res.stderr
    assert "Traceback" not in res.stderr
    assert {p.name: p.stat().st_mtime_ns for p in reference_run.iterdir()} == before


def test_resume_with_other_settings_is_refused(reference_run, scn_cli):
    res = scn_cli(*train_args(reference_run, steps=4096, extra=("--resume",)))
    assert res.returncode == 2 and "total_timesteps: 2048 there, 4096 now" in res.stderr


def test_resume_of_finished_run_changes_nothing(reference_run, scn_cli):
    before = (reference_run / "summary.json").read_bytes()
    res = scn_cli(*train_args(reference_run, extra=("--resume",)))
    assert res.returncode == 0
    assert (reference_run / "summary.json").read_bytes() == before


@pytest.mark.parametrize("damage", ["deleted", "bit-flipped"])
def test_finished_run_with_a_bad_policy_file_gets_it_again_from_its_final_checkpoint(
        reference_run, tmp_path, scn_cli, damage):
    run = tmp_path / "run"
    shutil.copytree(reference_run, run)
    policy = run / "policy.scn"
    if damage == "deleted":
        policy.unlink()
        res = scn_cli("eval", str(run), "--episodes", "1")
        assert res.returncode == 2 and "not finished" not in res.stderr
        assert f"{run} has finished, but its policy.scn is missing: scn train" in res.stderr
    else:
        flip(policy)
        res = scn_cli("eval", str(run), "--episodes", "1")
        assert res.returncode == 2 and "is not a valid scn policy file" in res.stderr
        assert "; the run has finished: scn train ... --resume on it writes the file again" \
            in res.stderr
    summary = (run / "summary.json").read_bytes()
    res = scn_cli(*train_args(run, extra=("--resume",)))
    assert res.returncode == 0, res.stderr
    (warning,) = res.stderr.strip().splitlines()
    what = "is missing" if damage == "deleted" else "is corrupt ("
    assert warning.startswith(f"scn: warning: {policy} {what}")
    assert warning.endswith("; written again from final.ckpt (the run's end)")
    assert policy.read_bytes() == (reference_run / "policy.scn").read_bytes()
    assert (run / "summary.json").read_bytes() == summary


def test_finished_run_with_no_policy_and_no_checkpoint_is_refused(reference_run, tmp_path,
                                                                  scn_cli):
    run = tmp_path / "run"
    shutil.copytree(reference_run, run)
    (run / "policy.scn").unlink()
    for ckpt in (run / "checkpoints").iterdir():
        ckpt.unlink()
    res = scn_cli(*train_args(run, extra=("--resume",)))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert line == (f"scn: error: {run} has finished, but {run / 'policy.scn'} is missing and "
                    "no intact checkpoint of the run's end is left to write it again from; "
                    "train the run again into another directory")
    assert not (run / "policy.scn").exists()


def flip(path: Path, n: int = 40) -> None:
    """Invert ``n`` bytes in the middle of a file (past any header)."""
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + n] = bytes(b ^ 0xFF for b in data[mid:mid + n])
    path.write_bytes(bytes(data))


def test_corrupt_checkpoint_on_resume(tmp_path, scn_cli, capfd):
    spec = RunSpec("Pendulum-v1", "linear", 0, 1024, checkpoint_every=1)
    train(spec, SMALL, str(tmp_path / "ref"))
    out = tmp_path / "corrupt"

    # a partial run: stop it after two iterations by raising from the progress callback
    def stop(info):
        if info.timesteps >= 512:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(spec, SMALL, str(out), progress=stop)
    ckpts = out / "checkpoints"
    previous = (ckpts / "latest-1.ckpt").read_bytes()  # iteration 1
    flip(ckpts / "latest.ckpt")
    (ckpts / "latest-1.ckpt").write_bytes(previous[:100])
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ScnError, match="no intact checkpoint") as err:
        train(spec, SMALL, str(out), resume=True)
    assert "latest.ckpt is corrupt" in str(err.value) and "\n" not in str(err.value)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot
    res = scn_cli("train", "--env", "Pendulum-v1", "--policy", "linear", "--seed", "0",
                  "--total-timesteps", "1024", "--out", str(out), "--checkpoint-every", "1",
                  "--ppo.num-steps", "256", "--ppo.num-minibatches", "4",
                  "--ppo.update-epochs", "2", "--resume", "--no-progress")
    assert res.returncode == 2 and "corrupt or truncated" in res.stderr

    # with latest-1.ckpt intact again, resume warns about latest.ckpt and continues from it
    (ckpts / "latest-1.ckpt").write_bytes(previous)
    capfd.readouterr()
    summary = train(spec, SMALL, str(out), resume=True)
    (warning,) = capfd.readouterr().err.splitlines()
    assert "latest.ckpt is corrupt" in warning and "from latest-1.ckpt" in warning
    assert summary.timesteps == 1024
    for name in ("episodes.csv", "policy.scn"):
        assert (out / name).read_bytes() == (tmp_path / "ref" / name).read_bytes()


class NanRewardEnv(gym.Env):
    """Rewards turn NaN after 600 steps, which must stop training with a clear error."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def __init__(self):
        self.steps = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.steps += 1
        reward = float("nan") if self.steps > 600 else float(-(action[0] ** 2))
        return np.zeros(2, np.float32), reward, False, self.steps % 100 == 0, {}


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path):
    gym.register("ScnTest/NanReward-v0", entry_point=NanRewardEnv)
    out = tmp_path / "nan"
    spec = RunSpec("ScnTest/NanReward-v0", "linear", 0, 2048, checkpoint_every=1)
    with pytest.raises(ScnError, match="NaN") as err:
        train(spec, SMALL, str(out))
    assert "last good checkpoint" in str(err.value)
    doc = serialization.msgpack_restore((out / "checkpoints" / "latest.ckpt").read_bytes())
    assert doc["timesteps"] == 512  # iterations 1-2 were good; iteration 3 saw NaN rewards
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize("args", [["--total-timesteps", "0"], ["--seed", "-1"],
                                  ["--env", "HalfCheetah-v9"], ["--policy", "scn-0"],
                                  ["--ppo.num-minibatches", "7"], ["--algo", "acktr"]])
def test_bad_train_input(tmp_path, args, scn_cli):
    out = tmp_path / "bad"
    base = {"--env": "Pendulum-v1", "--total-timesteps": "512", "--seed": "0",
            "--policy": "scn-16", "--ppo.num-minibatches": "4"}
    base.update(dict(zip(args[::2], args[1::2], strict=True)))
    flat = [x for kv in base.items() for x in kv]
    res = scn_cli("train", *flat, "--out", str(out), "--no-progress",
                  "--ppo.num-steps", "256")
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith("scn: error:") and "Traceback" not in res.stderr
    assert not out.exists()


def test_eval_views_and_noise(reference_run, scn_cli):
    policy, config = load_run(reference_run)
    clean = evaluate(policy, config["env_id"], episodes=3, seed=0)
    again = evaluate(policy, config["env_id"], episodes=3, seed=0)
    assert clean.returns == again.returns  # deterministic policy, seeded resets
    noisy = evaluate(policy, config["env_id"], episodes=3, action_noise=1.0, seed=0)
    assert noisy.returns != clean.returns
    lin = evaluate(policy, config["env_id"], episodes=3, view="linear", seed=0)
    assert lin.returns != clean.returns
    res = scn_cli("eval", str(reference_run), "--episodes", "2", "--obs-noise", "0.1",
                  "--module", "nonlinear", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["module"] == "nonlinear" and len(out["returns"]) == 2


@pytest.mark.parametrize(("args", "fragment"), [
    (["--episodes", "0"], "at least 1"),
    (["--action-noise", "-1"], "non-negative"),
])
def test_bad_eval_input(reference_run, args, fragment, scn_cli):
    res = scn_cli("eval", str(reference_run), *args)
    assert res.returncode == 2 and fragment in res.stderr


def test_eval_of_missing_run(tmp_path, scn_cli):
    res = scn_cli("eval", str(tmp_path))
    assert res.returncode == 2 and "not a run directory" in res.stderr


@pytest.mark.slow  # CI's second pass (pyproject.toml)
def test_envpool_backend_trains_and_resumes(tmp_path):
    pytest.importorskip("envpool")
    out = tmp_path / "envpool"
    spec = RunSpec("Hopper-v5", "scn-16", 0, 1024, backend="envpool", checkpoint_every=1)

    def stop(info):
        if info.timesteps >= 512:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(spec, SMALL, str(out), progress=stop)
    summary = train(spec, SMALL, str(out), resume=True)  # episodes in progress restart
    assert summary.timesteps == 1024 and summary.episodes > 0
    assert len(progress_rows(out)) == 4


def test_bootstrap_truncation_trains_differently_and_is_refused_on_jax_envs(tmp_path):
    """Pendulum's episodes all end by its 200-step time limit: bootstrapping there changes the
    value targets, hence the run; JAX-native envs cannot give the final observation."""
    run = RunSpec("Pendulum-v1", "scn-16", 3, 1024)
    base = dict(num_steps=512, num_minibatches=4, update_epochs=2)
    train(run, PPOConfig(**base), str(tmp_path / "off"))
    train(run, PPOConfig(**base, bootstrap_truncation=True), str(tmp_path / "on"))
    cfg = json.loads((tmp_path / "on" / "config.json").read_text())
    assert cfg["ppo"]["bootstrap_truncation"] is True
    params = [read_policy_file(tmp_path / d / "policy.scn")[1] for d in ("off", "on")]
    leaves = [np.concatenate([np.ravel(x) for x in jax.tree.leaves(p)]) for p in params]
    assert not np.array_equal(*leaves)
    with pytest.raises(ScnError, match="bootstrap_truncation needs the final observation"):
        train(RunSpec("scn/Merge-v1", "scn-16", 1, 2048, backend="jax"),
              PPOConfig(num_envs=8, num_steps=256, bootstrap_truncation=True),
              str(tmp_path / "jax"))
    assert not (tmp_path / "jax").exists()
