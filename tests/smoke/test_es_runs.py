"""ES: backend equivalence (serial, process, local Ray with a worker death), SIGKILL + resume,
refusals and bad input."""

import json
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from scn.envs import make_env
from scn.errors import ScnError
from scn.evaluate import evaluate, load_run
from scn.policies import read_policy_file
from scn.trainers import RunSpec, train
from scn.trainers.es import FINAL_EVAL_SEED, ESConfig
from scn.trainers.rollout import play_episodes

RUN = RunSpec("Hopper-v5", "scn-16", 7, 3000, checkpoint_every=1)
CFG = ESConfig(population=8, obs_norm_prob=0.5)


def params_of(out):
    return jax.tree.leaves(read_policy_file(out / "policy.scn")[1])


def assert_same_run(a, b):
    for x, y in zip(params_of(a), params_of(b), strict=True):
        np.testing.assert_array_equal(x, y)
    assert (a / "episodes.csv").read_bytes() == (b / "episodes.csv").read_bytes()


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("es") / "serial"
    summary = train(RUN, CFG, str(out))
    assert summary.extra["generations"] >= 3 and summary.timesteps >= 3000
    return out


def test_process_evaluator_matches_serial(serial_run, tmp_path):
    out = tmp_path / "process"
    train(RUN, ESConfig(population=8, obs_norm_prob=0.5, evaluator="process", num_workers=2),
             str(out))
    assert_same_run(serial_run, out)


@pytest.mark.slow  # CI's second pass (pyproject.toml)
def test_ray_evaluator_matches_serial_despite_a_worker_death(serial_run, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    import ray

    from scn.trainers.ray_evaluator import KILL_FILE_ENV

    kill_file = tmp_path / "kill-one-worker"
    kill_file.touch()
    monkeypatch.setenv(KILL_FILE_ENV, str(kill_file))
    out = tmp_path / "ray"
    try:
        train(RUN, ESConfig(population=8, obs_norm_prob=0.5, evaluator="ray", num_workers=2),
                 str(out))
    finally:
        ray.shutdown()
    assert not kill_file.exists(), "no worker died: the fault was not injected"
    assert_same_run(serial_run, out)


def test_es_run_directory(serial_run):
    summary = json.loads((serial_run / "summary.json").read_text())
    assert summary["algo"] == "es" and summary["episodes"] == 8 * summary["generations"]
    rows = (serial_run / "progress.csv").read_text().splitlines()
    assert rows[0].startswith("generation,timesteps,episodes,ep_return_mean,pop_return_mean")
    assert len(rows) == 1 + summary["generations"]
    policy, config = load_run(serial_run)
    assert policy.policy.head == "deterministic" and policy.obs_clip == 5.0
    assert policy.obs_min_var == 0.01  # es-starter's std floor travels with the policy file
    res = evaluate(policy, config["env_id"], episodes=2, action_noise=0.1, view="linear")
    assert len(res.returns) == 2
    # the final unperturbed policy, 10 noise-free episodes, not counted in the budget; the saved
    # policy replays them exactly
    final = summary["theta_eval"]
    assert final["episodes"] == 10 and final["counted_in_budget"] is False
    lengths = [int(row.split(",")[2]) for row in
               (serial_run / "episodes.csv").read_text().splitlines()[1:]]
    assert summary["timesteps"] == sum(lengths)  # the population's steps, nothing else
    replay = play_episodes(policy, make_env("Hopper-v5"), episodes=10,
                           seed=FINAL_EVAL_SEED + 1000 * RUN.seed)
    assert replay.returns == final["returns"]
    assert final["mean"] == pytest.approx(np.mean(final["returns"]))


def scn_es(out, extra=()):
    return [sys.executable, "-m", "scn.cli", "train", "--algo", "es", "--env", "Hopper-v5",
            "--policy", "scn-16", "--seed", "7", "--total-timesteps", "6000", "--out", str(out),
            "--checkpoint-every", "1", "--es.population", "8", "--es.obs-norm-prob", "0.5",
            "--no-progress", *extra]


def test_es_sigkill_then_resume_is_identical(tmp_path, sigkill_after_rows):
    ref = tmp_path / "ref"
    assert subprocess.run(scn_es(ref), capture_output=True, timeout=300).returncode == 0
    out = tmp_path / "killed"
    sigkill_after_rows(scn_es(out), out, rows=2)
    res = subprocess.run(scn_es(out, ("--resume",)), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert_same_run(ref, out)
    drop = ("wall_time_s", "steps_per_second")
    s1, s2 = (json.loads((d / "summary.json").read_text()) for d in (ref, out))
    assert {k: v for k, v in s1.items() if k not in drop} == \
        {k: v for k, v in s2.items() if k not in drop}


@pytest.mark.parametrize(("settings", "fragment"), [
    ({"population": 7}, "population must be even"),
    ({"population": 0}, "population must be an integer of at least 1"),
    ({"num_workers": 0, "evaluator": "process"}, "num_workers must be an integer of at least 1"),
    ({"sigma": 0.0}, "sigma must be finite and positive"),
    ({"sigma": -1.0}, "sigma must be finite and positive"),
    ({"sigma": float("nan")}, "sigma must be finite and positive"),
    ({"episodes": 0}, "episodes must be an integer of at least 1"),
    ({"obs_norm_prob": 2.0}, r"obs_norm_prob must be finite and in \[0, 1\]"),
    ({"evaluator": "jax"}, "backend 'jax'"),
])
def test_bad_es_config_is_refused_on_construction(settings, fragment):
    with pytest.raises(ScnError, match=fragment):
        ESConfig(**settings)


def test_es_backend_jax_needs_a_jax_env(tmp_path):
    with pytest.raises(ScnError, match="JAX-native"):
        train(RunSpec("Hopper-v5", "scn-16", 7, 3000, "jax"), ESConfig(population=8),
              str(tmp_path / "bad"))
    assert not (tmp_path / "bad").exists()


def test_episodes_per_member_average_the_same_members(tmp_path, monkeypatch):
    import csv

    from scn.trainers import es, evaluators

    played = []

    class Recording(evaluators.SerialEvaluator):
        def evaluate(self, task):
            res = super().evaluate(task)
            played.append((task, res))
            return res

    monkeypatch.setattr(es, "make_evaluator", lambda run, cfg: Recording(run.env_id, run.policy))
    out = tmp_path / "two"
    summary = train(RUN, ESConfig(population=8, obs_norm_prob=0.5, episodes=2), str(out))
    assert len(played) == 2 * summary.extra["generations"]
    with open(out / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for g, row in enumerate(rows):
        (first, a), (second, b) = played[2 * g:2 * g + 2]
        np.testing.assert_array_equal(first.noise_seeds, second.noise_seeds)
        assert not np.array_equal(first.episode_seeds, second.episode_seeds)
        assert float(row["pop_return_max"]) == pytest.approx(((a.returns + b.returns) / 2).max())
    assert summary.episodes == 2 * 8 * summary.extra["generations"]
    assert summary.timesteps == sum(int(res.lengths.sum()) for _, res in played)


def test_ray_address_that_does_not_answer(tmp_path):
    pytest.importorskip("ray")
    start = time.time()
    with pytest.raises(ScnError, match="does not answer"):
        train(RUN, ESConfig(population=8, evaluator="ray", ray_address="127.0.0.1:1"),
              str(tmp_path / "ray"))
    assert time.time() - start < 30


def test_es_cli_bad_input(tmp_path):
    base = [sys.executable, "-m", "scn.cli", "train", "--algo", "es", "--env", "Pendulum-v1",
            "--total-timesteps", "1000", "--no-progress"]
    for extra, fragment in [(["--es.population", "5"], "even"),
                            (["--es.sigma", "0"], "sigma"),
                            (["--backend", "envpool"], "supports the backends gymnasium, jax")]:
        out = tmp_path / "x"
        res = subprocess.run([*base, "--out", str(out), *extra], capture_output=True, text=True,
                             timeout=120)
        assert res.returncode == 2 and fragment in res.stderr, res.stderr
        assert "Traceback" not in res.stderr and not out.exists()


def test_checkpoint_of_the_trainer_before_the_contract_resumes(serial_run, tmp_path, capsys):
    """ES checkpoints written before the shared lifecycle named the counter "generation"."""
    from flax import serialization

    out = tmp_path / "old"

    def stop(info):
        if info.timesteps >= 1000:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(RUN, CFG, str(out), progress=stop)
    latest = out / "checkpoints" / "latest.ckpt"
    doc = serialization.msgpack_restore(latest.read_bytes())
    doc["state"]["generation"] = doc["state"].pop("iteration")
    doc.pop("sha256")  # files of that time had no checksum
    doc.pop("log_sha256")  # nor digests of the logs
    doc["version"] = 1
    latest.write_bytes(serialization.msgpack_serialize(doc))
    capsys.readouterr()
    train(RUN, CFG, str(out), resume=True)
    assert "warning" not in capsys.readouterr().err  # resumed from that file, no fallback
    assert_same_run(serial_run, out)
