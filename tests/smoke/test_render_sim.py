"""``scn render`` of trained MuJoCo and PyBullet runs, headless: GIF and MP4 written whole, the
filmed episode scoring what ``scn eval`` scores for its seed; ``scn train --capture-video``
leaving training as it was; ``scn archive --with-videos``."""

from __future__ import annotations

import json
import warnings

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from scn.cli import main
from scn.envs.pybullet import ATLAS_ID
from scn.evaluate import evaluate, load_run
from scn.render import render_episode

PPO_TINY = ["--ppo.num-steps", "256", "--ppo.num-minibatches", "4", "--ppo.update-epochs", "1"]


def _train(out, env_id: str, *extra: str) -> None:
    main(["train", "--env", env_id, "--policy", "scn-4", "--seed", "1", "--total-timesteps",
          "512", "--no-progress", "--out", str(out), *PPO_TINY, *extra])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Trained runs by env id, made on first use (two PPO iterations each)."""
    root, made = tmp_path_factory.mktemp("runs"), {}

    def get(env_id: str):
        if env_id not in made:
            made[env_id] = root / env_id.replace("/", "_")
            _train(made[env_id], env_id)
        return made[env_id]
    return get


def _not_blank(frame: np.ndarray) -> None:
    """A drawn scene: spread-out values, more colours than a caption on a flat background (a
    GIF has at most ``scn.render.video.GIF_COLOURS``)."""
    assert frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 10 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 16


def _check_gif(path, n_frames: int, size: tuple[int, int]) -> None:
    with Image.open(path) as im:
        assert im.n_frames == n_frames and im.size == size
        im.seek(n_frames // 2)
        _not_blank(np.asarray(im.convert("RGB")))


def _check_mp4(path, size: tuple[int, int]) -> None:
    with warnings.catch_warnings():  # JAX warns of any fork; ffmpeg is exec'd at once
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        with imageio.get_reader(path, format="FFMPEG") as reader:
            frames = [np.asarray(f) for f in reader]
    assert frames[0].shape == (size[1], size[0], 3) and len(frames) > 2
    _not_blank(frames[len(frames) // 2])


@pytest.mark.parametrize("env_id", ["HalfCheetah-v5", "HopperBulletEnv-v0", ATLAS_ID])
def test_a_trained_run_films_the_episode_eval_scores(env_id, runs, roboschool_assets, tmp_path):
    """The whole episode of seed 3, as GIF and as MP4: the return is the evaluation's, exactly
    (the env made with a render mode, the frames taken, change nothing the policy sees)."""
    run = runs(env_id)
    policy, _ = load_run(run)
    expected = evaluate(policy, env_id, episodes=1, seed=3)
    size = (96, 72)
    for suffix in (".gif", ".mp4"):
        out = tmp_path / f"episode{suffix}"
        info = render_episode(out, run_dir=run, seed=3, size=size, fps=2.0)
        assert info["return"] == expected.returns[0] and info["steps"] == expected.lengths[0]
        assert info["outcome"] in ("terminated", "time limit")
        if suffix == ".gif":
            _check_gif(out, info["frames"], size)
        else:
            _check_mp4(out, size)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode.gif", "episode.mp4"]


def test_random_actions_time_and_size_limits_through_the_cli(tmp_path, capsys):
    out = tmp_path / "deep" / "cheetah.mp4"
    main(["render", "--env", "HalfCheetah-v5", "--random", "--out", str(out), "--seconds", "1",
          "--size", "64", "48", "--seed", "2"])
    line = capsys.readouterr().out
    assert "20 steps" in line and "(stopped)" in line  # 1 s at 20 steps/s
    _check_mp4(out, (64, 48))
    strip = tmp_path / "hopper.png"
    main(["render", "--env", "HopperBulletEnv-v0", "--random", "--out", str(strip),
          "--max-steps", "10", "--size", "64", "48"])
    assert Image.open(strip).size == (6 * 64, 48)


def test_a_failed_write_leaves_nothing(tmp_path, monkeypatch):
    from scn.render import video

    out = tmp_path / "episode.gif"
    out.write_bytes(b"an earlier film")

    def broken(frames, path, fps):
        path.write_bytes(b"half a gif")
        raise OSError(28, "No space left on device")
    monkeypatch.setitem(video._WRITERS, ".gif", broken)
    with pytest.raises(OSError):
        render_episode(out, env_id="Hopper-v5", max_steps=3, size=(32, 32))
    assert [p.name for p in tmp_path.iterdir()] == ["episode.gif"]
    assert out.read_bytes() == b"an earlier film"


def test_capture_video_films_without_changing_training(runs, tmp_path, capsys):
    """--capture-video 2 on a two-iteration run: one film (iteration 2, the last), the same
    episodes.csv and policy as the run without it; scn archive leaves the film out unless
    --with-videos, and adds it later to the run archived without it."""
    plain = runs("HalfCheetah-v5")
    filmed = tmp_path / "runs" / "filmed"
    _train(filmed, "HalfCheetah-v5", "--capture-video", "2")
    assert (filmed / "episodes.csv").read_bytes() == (plain / "episodes.csv").read_bytes()
    assert (filmed / "policy.scn").stat().st_size == (plain / "policy.scn").stat().st_size
    assert sorted(p.name for p in (filmed / "videos").iterdir()) == ["iteration-000002.mp4"]
    _check_mp4(filmed / "videos" / "iteration-000002.mp4", (320, 240))
    summary = json.loads((filmed / "summary.json").read_text())
    assert summary["timesteps"] == 512

    archive = tmp_path / "archive"
    main(["archive", str(tmp_path / "runs"), str(archive)])
    assert not (archive / "filmed" / "videos").exists()
    main(["archive", str(tmp_path / "runs"), str(archive), "--with-videos"])
    assert "1 video(s) added" in capsys.readouterr().out
    assert (archive / "filmed" / "videos" / "iteration-000002.mp4").read_bytes() == \
        (filmed / "videos" / "iteration-000002.mp4").read_bytes()
