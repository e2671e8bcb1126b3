"""Filming a Gymnasium episode: a wrapper that keeps captioned frames and changes nothing else.

``Recorder`` sits outermost on an env made with ``render_mode="rgb_array"``; the episode is
played by whoever plays it (``scn.trainers.rollout.play_episodes`` for a trained policy, the
same loop as ``scn eval``), and the wrapper only reads: after each reset and kept step it calls
``render()``, which draws the simulator's state without stepping it (MuJoCo's ``mjv_updateScene``,
PyBullet's ``getCameraImage``). So a filmed episode is the evaluated episode, return for return
(``tests/smoke/test_render_sim.py`` plays both and compares).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from PIL import Image

from scn.envs.driving.render import caption


def native_fps(env: gym.Env) -> float:
    """Env steps per simulated second: ``1 / dt`` where the env has a step duration (MuJoCo,
    PyBullet), else its ``render_fps``, else 30."""
    dt = getattr(env.unwrapped, "dt", None)
    if isinstance(dt, int | float) and dt > 0:
        return 1.0 / float(dt)
    fps = (env.metadata or {}).get("render_fps")
    return float(fps) if isinstance(fps, int | float) and fps > 0 else 30.0


def stride(native: float, fps: float) -> int:
    """Keep every ``stride``-th step so that the film plays in real time at no more than
    ``fps`` frames per second (Hopper's 125 steps/s at 30 frames/s: every 5th, 25 frames/s)."""
    return max(1, math.ceil(native / fps - 1e-9))


class Recorder(gym.Wrapper):
    """Keeps every ``every``-th frame of each episode (and its first and last), captioned with the
    simulated time and the return so far; ``max_steps`` truncates the episode (outcome
    ``stopped``). ``size``: frames are resized to ``(width, height)`` where the env draws
    another size (Atari's emulator screen)."""

    def __init__(self, env: gym.Env, every: int, steps_per_s: float,
                 max_steps: int | None = None, size: tuple[int, int] | None = None,
                 ended: str = "terminated"):
        super().__init__(env)
        self.every, self.steps_per_s, self.max_steps = every, steps_per_s, max_steps
        self.size, self.ended = size, ended
        self.frames: list[Image.Image] = []
        self.steps, self.total, self.outcome = 0, 0.0, "stopped"

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.steps, self.total, self.outcome = 0, 0.0, "stopped"
        self.frames = [self._frame()]
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps, self.total = self.steps + 1, self.total + float(reward)
        stop = self.max_steps is not None and self.steps >= self.max_steps
        if terminated or truncated or stop:
            self.outcome = self.ended if terminated else "time limit" if truncated else "stopped"
            self.frames.append(self._frame(self.outcome))
        elif self.steps % self.every == 0:
            self.frames.append(self._frame())
        return obs, reward, terminated, truncated or stop, info

    def _frame(self, outcome: str | None = None) -> Image.Image:
        image = Image.fromarray(np.asarray(self.env.render(), np.uint8)).convert("RGB")
        if self.size is not None and image.size != self.size:
            image = image.resize(self.size, Image.Resampling.NEAREST)
        text = f"t {self.steps / self.steps_per_s:5.1f} s  return {self.total:8.1f}"
        return caption(image, text if outcome is None else f"{outcome}\n{text}")
