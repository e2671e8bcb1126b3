"""Training on the driving envs through the CLI: PPO inside XLA (--backend jax) with SIGKILL and
resume, ES with the in-XLA evaluator, the Gymnasium path, eval and render."""

import json
import sys

import pytest

ENV = "scn/Merge-v1"
TINY_PPO = ["--ppo.num-envs", "8", "--ppo.num-steps", "32", "--ppo.num-minibatches", "2",
            "--ppo.update-epochs", "1"]




def ppo_args(out, steps, extra=()):
    return ["train", "--env", ENV, "--backend", "jax", "--policy", "scn-16", "--seed", "2",
            "--total-timesteps", str(steps), "--out", str(out), "--checkpoint-every", "1",
            "--no-progress", *TINY_PPO, *extra]


def untimed(path):
    s = json.loads((path / "summary.json").read_text())
    return {k: v for k, v in s.items() if k not in ("wall_time_s", "steps_per_second")}


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory, scn_cli):
    out = tmp_path_factory.mktemp("ppo") / "run"
    res = scn_cli(*ppo_args(out, 12 * 256))
    assert res.returncode == 0, res.stderr
    return out


def test_ppo_jax_backend_sigkill_resume_is_exact(ppo_run, tmp_path, scn_cli, sigkill_after_rows):
    out = tmp_path / "cut"
    sigkill_after_rows([sys.executable, "-m", "scn.cli", *ppo_args(out, 12 * 256)], out, rows=5)
    res = scn_cli(*ppo_args(out, 12 * 256, ["--resume"]))
    assert res.returncode == 0, res.stderr
    assert untimed(out) == untimed(ppo_run)
    assert (out / "episodes.csv").read_text() == (ppo_run / "episodes.csv").read_text()
    assert (out / "policy.scn").read_bytes() == (ppo_run / "policy.scn").read_bytes()


def test_eval_of_a_driving_run(ppo_run, scn_cli):
    res = scn_cli("eval", str(ppo_run), "--episodes", "3", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["env_id"] == ENV and len(out["returns"]) == 3


def test_es_jax_evaluator_run(tmp_path, scn_cli):
    out = tmp_path / "es"
    res = scn_cli("train", "--algo", "es", "--env", ENV, "--policy", "linear",
                  "--total-timesteps", "3000", "--es.population", "8", "--backend", "jax",
                  "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["timesteps"] >= 3000 and s["episodes"] % 8 == 0


@pytest.mark.slow  # CI's second pass (pyproject.toml)
def test_gymnasium_backend_trains_a_driving_env(tmp_path, scn_cli):
    out = tmp_path / "gym"
    res = scn_cli("train", "--env", ENV, "--policy", "mlp-64", "--total-timesteps", "256",
                  "--ppo.num-steps", "128", "--ppo.num-minibatches", "2",
                  "--ppo.update-epochs", "1", "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "summary.json").read_text())["timesteps"] == 256


def test_bad_input(tmp_path, scn_cli):
    res = scn_cli("train", "--env", "scn/Merj-v0", "--backend", "jax", "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "did you mean scn/Merge-v1" in res.stderr
    res = scn_cli("train", "--env", "Hopper-v5", "--backend", "jax", "--out", str(tmp_path / "y"))
    assert res.returncode == 2 and "JAX-native" in res.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_render_a_run_and_a_random_episode(ppo_run, tmp_path, scn_cli):
    from PIL import Image

    res = scn_cli("render", str(ppo_run), "--out", str(tmp_path / "ep.gif"), "--max-steps", "20")
    assert res.returncode == 0, res.stderr
    gif = Image.open(tmp_path / "ep.gif")
    assert gif.n_frames == 21 and "20 steps" in res.stdout
    res = scn_cli("render", "--env", "scn/UnprotectedLeftTurn-v1", "--random", "--out",
                  str(tmp_path / "strip.png"), "--max-steps", "15")
    assert res.returncode == 0, res.stderr
    strip = Image.open(tmp_path / "strip.png")
    assert strip.width > 3 * strip.height  # a horizontal strip of frames
    bad = scn_cli("render", str(ppo_run), "--out", str(tmp_path / "ep.webm"))
    assert bad.returncode == 2 and ".gif, .mp4 or .png" in bad.stderr
