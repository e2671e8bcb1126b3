"""PPO on an Atari game at the paper's protocol: whole-game episodes, SIGKILL + exact resume,
scn eval, scn render, scn params (tiny budgets: the CNN is the cost)."""

import csv
import json
import sys

import jax
import numpy as np
import pytest

from scn.policies import read_policy_file

pytest.importorskip("ale_py")
ENV = "BreakoutNoFrameskip-v4"


def train_args(out, extra=()):
    # 3 iterations of 1 env x 64 steps: random Breakout games last ~150-250 agent steps
    return ["train", "--env", ENV, "--policy", "cnn-scn-8", "--seed", "0",
            "--total-timesteps", "192", "--out", str(out), "--checkpoint-every", "1",
            "--ppo.num-envs", "1", "--ppo.num-steps", "64", "--ppo.num-minibatches", "2",
            "--ppo.update-epochs", "1", "--no-progress", *extra]


def _dicts(d):
    if isinstance(d, dict):
        yield d
        for v in d.values():
            yield from _dicts(v)


def rows(path, name):
    with open(path / name, newline="") as f:
        return [{k: v for k, v in r.items() if k not in ("sps", "wall_s")}
                for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory, scn_cli):
    out = tmp_path_factory.mktemp("atari") / "run"
    res = scn_cli(*train_args(out), timeout=600)
    assert res.returncode == 0, res.stderr
    return out


def test_atari_defaults_and_whole_game_episodes(reference_run):
    cfg = json.loads((reference_run / "config.json").read_text())
    ppo = next(v for v in _dicts(cfg) if "anneal_clip" in v)
    # Baselines' Atari settings under the flags given: clip annealed, no normalisation
    assert (ppo["anneal_clip"], ppo["norm_obs"], ppo["norm_reward"]) == (True, False, False)
    assert (ppo["ent_coef"], ppo["learning_rate"], ppo["clip_coef"]) == (0.01, 2.5e-4, 0.1)
    assert (ppo["num_envs"], ppo["num_steps"]) == (1, 64)  # the flags given win
    progress = rows(reference_run, "progress.csv")
    assert [float(r["clip_coef"]) for r in progress] == pytest.approx([0.1, 0.1 * 2 / 3,
                                                                       0.1 / 3])
    episodes = rows(reference_run, "episodes.csv")
    assert episodes, "no Breakout game finished in 192 steps"
    # whole games: all five lives (a lost life alone lasts far fewer steps), raw points
    assert all(int(e["length"]) > 40 for e in episodes)
    assert all(float(e["return"]) == int(float(e["return"])) >= 0 for e in episodes)
    policy, _params, norm, _ = read_policy_file(reference_run / "policy.scn")
    assert policy.spec.name == "cnn-scn-8" and norm is None and policy.obs_shape == (4, 84, 84)


def test_sigkill_then_resume_is_identical(reference_run, tmp_path, scn_cli, sigkill_after_rows):
    out = tmp_path / "killed"
    sigkill_after_rows([sys.executable, "-m", "scn.cli", *train_args(out)], out, rows=1,
                       timeout=600)
    res = scn_cli(*train_args(out, extra=("--resume",)), timeout=600)
    assert res.returncode == 0, res.stderr
    a = jax.tree.leaves(read_policy_file(out / "policy.scn")[1])
    b = jax.tree.leaves(read_policy_file(reference_run / "policy.scn")[1])
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert rows(out, "episodes.csv") == rows(reference_run, "episodes.csv")
    assert rows(out, "progress.csv") == rows(reference_run, "progress.csv")


def test_eval_render_and_params(reference_run, tmp_path, capsys):
    """In this process (each scn subprocess would import JAX and compile the CNN again)."""
    from PIL import Image

    from scn.cli import main
    from scn.evaluate import evaluate, load_run
    from scn.render import render_episode

    policy, config = load_run(reference_run)
    result = evaluate(policy, config["env_id"], episodes=1, seed=0)
    # one whole game, lost lives reset inside as in training (so the ball is launched again)
    assert len(result.returns) == 1 and result.returns[0] >= 0 and result.lengths[0] > 40
    gif = tmp_path / "game.gif"
    info = render_episode(gif, run_dir=reference_run, max_steps=12)
    assert info["steps"] == 12
    with Image.open(gif) as im:
        assert im.size == (160, 210) and im.n_frames == 13
    main(["params", "--env", ENV, "--policy", "cnn-scn-8", "cnn-mlp-512", "cnn-mlp-8", "--json"])
    counts = {r["policy"]: r for r in json.loads(capsys.readouterr().out)}
    trunk = 8 * 8 * 4 * 32 + 32 + 4 * 4 * 32 * 64 + 64 + 3 * 3 * 64 * 64 + 64
    assert counts["cnn-mlp-512"]["params"] == trunk + 3136 * 512 + 512 + 512 * 4 + 4
    assert counts["cnn-scn-8"]["params"] == trunk + 3136 * 8 + 8 + 8 * 4 + 3136 * 4 + 4
    assert counts["cnn-scn-8"]["percent_of"] == "cnn-mlp-512"
    assert counts["cnn-mlp-512"]["critic_head"] == 512 + 1  # linear on the shared fc 512
    assert counts["cnn-scn-8"]["critic_head"] == 3136 * 512 + 512 + 512 + 1
