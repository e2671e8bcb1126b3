"""``scn render``: play one episode with a trained policy (or random actions) and save it as an
animated GIF, an MP4 video or a PNG strip, its time and return drawn on every frame.

Four kinds of env, by family (``scn.envs.family_of``), each drawn by its own renderer:

* ``driving`` (JAX-native): top-down, ``scn.envs.driving.render``;
* ``atari`` / ``ale``: one whole game of the evaluation stack, the emulator's screen;
* ``mujoco``: Gymnasium's ``rgb_array`` renderer on headless OpenGL (``scn.render.gl`` picks
  EGL or OSMesa);
* ``pybullet``: PyBullet's TinyRenderer, which needs neither OpenGL nor a display.

A trained policy plays its deterministic action (clipped to the action bounds), through
``scn.trainers.rollout.play_episodes`` for the Gymnasium families: the loop ``scn eval`` runs,
with the frames taken by a wrapper that only reads (``scn.render.frames``), so the film shows the
episode an evaluation of that seed scores. Everything that can be refused (output format, the
run, the env, a missing OpenGL or ffmpeg) is refused before anything is played or written, and
the file appears whole or not at all (``scn.render.video``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from scn.errors import ScnError
from scn.render.frames import Recorder, native_fps, stride
from scn.render.gl import mujoco_gl
from scn.render.video import check_output, write_frames

FILMED = ("driving", "atari", "ale", "mujoco", "pybullet")
"""The env families ``scn render`` draws."""
ATARI_STEPS_PER_S = 15.0
"""An Atari agent step is 4 emulator frames at 60 frames/s."""


def render_episode(out: str | Path, run_dir: str | Path | None = None, env_id: str | None = None,
                   seed: int = 0, max_steps: int | None = None, *, seconds: float | None = None,
                   size: tuple[int, int] | None = None, fps: float = 30.0) -> dict[str, Any]:
    """Write ``out`` (.gif, .mp4 or .png strip) of one episode; returns its steps, return,
    outcome and frame count.

    With ``run_dir`` the run's deterministic policy drives (its env unless ``env_id`` is given);
    without it, uniformly random actions in ``env_id``. ``max_steps`` / ``seconds`` (simulated)
    stop the episode early; ``size`` is ``(width, height)`` in pixels (default: the env's own);
    ``fps`` caps the frame rate (steps are skipped to keep real time).
    """
    out = check_output(out)
    policy = None
    if run_dir is not None:
        from scn.evaluate import load_run

        policy, config = load_run(run_dir)
        env_id = env_id or config["env_id"]
    if env_id is None:
        raise ScnError("random actions need an env id (scn render --env ENV_ID --random)")
    return film(out, policy, env_id, seed, max_steps, seconds=seconds, size=size, fps=fps)


def check_film(max_steps: int | None = None, seconds: float | None = None,
               size: tuple[int, int] | None = None, fps: float = 30.0) -> None:
    """Refuse limits, sizes and frame rates that make no film."""
    if max_steps is not None and max_steps < 1:
        raise ScnError(f"max_steps must be at least 1, got {max_steps}")
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise ScnError(f"seconds must be positive, got {seconds}")
    if size is not None and (len(size) != 2 or min(size) < 16 or max(size) > 4096):
        raise ScnError(f"size is WIDTH HEIGHT in pixels, each 16 to 4096, got {size}")
    if not (math.isfinite(fps) and 0 < fps <= 120):
        raise ScnError(f"fps must be in (0, 120], got {fps}")


def renderable(env_id: str) -> str:
    """The family of ``env_id`` if ``scn render`` draws it (MuJoCo: with a headless OpenGL
    chosen); otherwise a ScnError naming what it draws."""
    from scn.envs import family_of, is_jax_env, jax_env_ids

    family = family_of(env_id)
    name = None if family is None else family.name
    if name not in FILMED or (name == "driving" and not is_jax_env(env_id)):
        raise ScnError(f"scn render draws the driving envs ({', '.join(jax_env_ids())}), Atari "
                       "games (e.g. BreakoutNoFrameskip-v4), MuJoCo tasks (e.g. HalfCheetah-v5) "
                       f"and PyBullet tasks (e.g. HopperBulletEnv-v0), not {env_id}")
    if name == "mujoco":
        mujoco_gl()
    return name


def film(out: str | Path, policy: Any, env_id: str, seed: int = 0, max_steps: int | None = None,
         *, seconds: float | None = None, size: tuple[int, int] | None = None,
         fps: float = 30.0) -> dict[str, Any]:
    """``render_episode`` for a policy already loaded (``scn.policies.load_policy``; None:
    random actions): what ``scn train --capture-video`` films with."""
    out = check_output(out)
    check_film(max_steps, seconds, size, fps)
    family = renderable(env_id)
    if family == "driving":
        return _film_driving(out, policy, env_id, seed, max_steps, seconds, size, fps)
    return _film_gym(out, policy, env_id, family, seed, max_steps, seconds, size, fps)


def _limit(max_steps: int | None, seconds: float | None, steps_per_s: float) -> int | None:
    """The step limit of ``max_steps`` and ``seconds``, whichever comes first."""
    limits = [n for n in (max_steps, None if seconds is None
                          else max(1, math.ceil(seconds * steps_per_s - 1e-9))) if n is not None]
    return min(limits) if limits else None


def _make(env_id: str, family: str, size: tuple[int, int] | None):
    """The env of ``env_id`` drawing ``rgb_array`` frames of ``size`` where it can be told."""
    from scn.envs import make_env

    if family == "atari":
        from scn.envs.atari import make_atari

        return make_atari(env_id, training=False, render_mode="rgb_array")
    if family == "mujoco":
        return make_env(env_id, render_mode="rgb_array", **_mujoco_view(env_id, size))
    env = make_env(env_id, render_mode="rgb_array")
    if family == "pybullet" and size is not None:  # the package's camera reads these
        env.unwrapped._render_width, env.unwrapped._render_height = size
    return env


def _mujoco_view(env_id: str, size: tuple[int, int] | None) -> dict[str, Any]:
    """MuJoCo's camera and frame size: the model's ``track`` camera, which follows the body
    (Gymnasium's default free camera lets HalfCheetah run out of the frame; a model without one
    gets the free camera all the same), unless the id's own arguments name a camera."""
    from scn.envs.ids import split_env_id

    own = split_env_id(env_id)[1]
    view = {} if {"camera_name", "camera_id"} & set(own) else {"camera_name": "track"}
    return view if size is None else {**view, "width": size[0], "height": size[1]}


def _play_random(env, seed: int) -> None:
    """One episode of uniformly random actions (the action space seeded with ``seed``)."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated


def _gl_failure(e: Exception) -> bool:
    """Whether ``e`` is OpenGL failing under MuJoCo (PyOpenGL's errors, MuJoCo's fatal one)."""
    return type(e).__module__.split(".")[0] in ("OpenGL", "mujoco") or "OpenGL" in str(e)


def _film_gym(out: Path, policy: Any, env_id: str, family: str, seed: int,
              max_steps: int | None, seconds: float | None, size: tuple[int, int] | None,
              fps: float) -> dict[str, Any]:
    from scn.trainers.rollout import play_episodes

    atari = family in ("atari", "ale")
    env = _make(env_id, family, size)
    try:
        steps_per_s = ATARI_STEPS_PER_S if atari else native_fps(env)
        rec = Recorder(env, stride(steps_per_s, fps), steps_per_s,
                       _limit(max_steps, seconds, steps_per_s), size if atari else None,
                       ended="game over" if atari else "terminated")
        if policy is None:
            _play_random(rec, seed)
            total = rec.total
        else:
            total = play_episodes(policy, rec, 1, seed=seed).returns[0]
    except Exception as e:
        if family == "mujoco" and _gl_failure(e):
            raise ScnError(f"MuJoCo could not render with MUJOCO_GL={mujoco_gl()} "
                           f"({type(e).__name__}: {e}); unset MUJOCO_GL to let scn choose") from e
        raise
    finally:
        env.close()
    write_frames(rec.frames, out, steps_per_s / rec.every)
    return {"steps": rec.steps, "return": float(total), "outcome": rec.outcome,
            "frames": len(rec.frames)}


def _film_driving(out: Path, policy: Any, env_id: str, seed: int, max_steps: int | None,
                  seconds: float | None, size: tuple[int, int] | None,
                  fps: float) -> dict[str, Any]:
    """A driving episode, drawn top-down from the JAX state."""
    import jax

    from scn.envs import make_jax_env
    from scn.envs.driving.render import render_frame

    env = make_jax_env(env_id)
    size = size or (480, 480)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state, obs = reset(jax.random.key(seed))
    rng = np.random.default_rng(seed)
    every = stride(1.0 / env.dt, fps)
    total, outcome, frames, steps = 0.0, "time limit", [], 0
    limit = _limit(max_steps, seconds, 1.0 / env.dt)
    limit = env.max_steps if limit is None else min(limit, env.max_steps)
    for t in range(limit):
        if t % every == 0:
            frames.append(render_frame(env, state, size,
                                       text=f"t {t * env.dt:5.1f} s  return {total:8.1f}"))
        if policy is None:
            action = rng.uniform(env.action_low, env.action_high, env.act_size)
        else:
            action = policy.act(np.asarray(obs), np.float32(t * env.dt))
        state, obs, reward, done, info = step(state, np.asarray(action, np.float32))
        total, steps = total + float(reward), t + 1
        if bool(done):
            outcome = "crash" if bool(info["crash"]) else "goal" if bool(info["goal"]) else \
                "time limit"
            break
    else:
        if limit < env.max_steps:
            outcome = "stopped"
    frames.append(render_frame(env, state, size,
                               text=f"{outcome}\nt {steps * env.dt:5.1f} s  return {total:8.1f}"))
    write_frames(frames, out, 1.0 / (env.dt * every))
    return {"steps": steps, "return": total, "outcome": outcome, "frames": len(frames)}
