"""``scn train --capture-video N``: a short film of the policy as training goes.

``VideoCapture`` is the lifecycle's snapshot hook (``scn.trainers.base.Snapshot``): after every
N-th iteration, and after the last, it has the learner write its current policy to a temporary
file (``Learner.save_policy``, which reads the learner's state and changes none of it), loads
it as ``scn eval`` would and films one episode of its deterministic action into
``RUN_DIR/videos/iteration-NNNNNN.mp4``. It plays in an env of its own, with its own seed, so the
training episodes, their order and the random streams are the same with and without it
(``tests/smoke/test_render_sim.py`` compares episodes.csv); the lifecycle leaves its time out of
the run's wall time. ``scn archive`` leaves ``videos/`` out unless given ``--with-videos``.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scn.errors import ScnError
from scn.render import check_film, film, renderable
from scn.render.video import check_output
from scn.rundir import VIDEOS


@dataclass(frozen=True)
class VideoCapture:
    """Films the deterministic policy every ``every`` iterations (and at the end) of a run of
    ``env_id``. Building it checks everything a film needs (the env family, OpenGL, ffmpeg), so
    that a run that cannot be filmed is refused before it starts."""

    env_id: str
    every: int
    seconds: float = 10.0
    """Simulated seconds per film (an episode that ends sooner ends the film)."""
    size: tuple[int, int] = (320, 240)
    fps: float = 15.0
    suffix: str = ".mp4"
    seed: int = 0
    """The film's episode seed, the same every time so that films compare."""

    def __post_init__(self):
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise ScnError(f"--capture-video takes a number of iterations of at least 1, got "
                           f"{self.every!r}")
        check_output(f"film{self.suffix}")
        check_film(None, self.seconds, self.size, self.fps)
        from scn.envs import check_env_id

        check_env_id(self.env_id)  # an unknown id is named as such, before what can be filmed
        renderable(self.env_id)

    def path(self, run_dir: Path, iteration: int) -> Path:
        return Path(run_dir) / VIDEOS / f"iteration-{iteration:06d}{self.suffix}"

    def __call__(self, run_dir: Path, iteration: int, done: bool,
                 save_policy: Callable[[Path, dict[str, Any]], None]) -> None:
        if not done and iteration % self.every:
            return
        from scn.policies import load_policy

        with tempfile.TemporaryDirectory(prefix="scn-capture-") as tmp:
            path = Path(tmp) / "policy.scn"
            save_policy(path, {"env_id": self.env_id, "iteration": iteration})
            policy = load_policy(path)
        film(self.path(run_dir, iteration), policy, self.env_id, self.seed,
             seconds=self.seconds, size=self.size, fps=self.fps)
