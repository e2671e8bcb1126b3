"""The Roboschool family on PyBullet: ``pybullet-envs-gymnasium``'s locomotion tasks and our
``scn/AtlasForwardWalkBulletEnv-v0`` (``scn.envs.pybullet.atlas``).

The package's walkers keep Roboschool's robots, observations and reward code on PyBullet; the
paper's six Roboschool v1 tasks map to ``ROBOSCHOOL_IDS``. Nothing here imports pybullet at module
import time: ``register`` (which ``import scn.envs`` calls) registers the six ids with string entry
points, so ``gymnasium.make("HopperBulletEnv-v0")`` works after ``import scn.envs`` and imports
PyBullet only then.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
from typing import ClassVar

import gymnasium as gym
import numpy as np

from scn.envs.pybullet.assets import FETCH_COMMAND, assets_root, fetch_roboschool

ATLAS_ID = "scn/AtlasForwardWalkBulletEnv-v0"

ROBOSCHOOL_IDS = ("HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "HalfCheetahBulletEnv-v0",
                  "AntBulletEnv-v0", "HumanoidBulletEnv-v0", ATLAS_ID)
"""The paper's Roboschool tasks, in Table 1's order."""

PAPER_NAMES = {"HopperBulletEnv-v0": "Roboschool Hopper",
               "Walker2DBulletEnv-v0": "Roboschool Walker2d",
               "HalfCheetahBulletEnv-v0": "Roboschool HalfCheetah",
               "AntBulletEnv-v0": "Roboschool Ant",
               "HumanoidBulletEnv-v0": "Roboschool Humanoid",
               ATLAS_ID: "Roboschool AtlasForwardWalk"}
"""Each task's row name in the paper's tables."""


def is_bullet_id(env_id: str) -> bool:
    """Whether an id belongs to the family (the package's ids and ours end the same way)."""
    return env_id.endswith("BulletEnv-v0")


BATCHED_ENTRY_POINTS = {env_id: f"scn.envs.pybullet.batched:{env_id.removesuffix('-v0')}"
                        for env_id in ROBOSCHOOL_IDS if env_id != ATLAS_ID}
"""The package's ids, built by our subclasses with batched PyBullet calls
(``scn.envs.pybullet.batched``; ``ID@batched=False`` builds the package's own robot)."""


# the package's spec of each walker (pybullet_envs_gymnasium/__init__.py): its reward threshold;
# all five have episodes of at most 1000 steps
_THRESHOLDS = {"HopperBulletEnv-v0": 2500.0, "Walker2DBulletEnv-v0": 2500.0,
               "HalfCheetahBulletEnv-v0": 3000.0, "AntBulletEnv-v0": 2500.0,
               "HumanoidBulletEnv-v0": None}


def register() -> None:
    """Register the six ids with Gymnasium, the package's five built by our batched envs, without
    importing PyBullet (string entry points); idempotent. The package registers its own entry
    points when it is first imported: ``scn.envs.pybullet.batched`` calls this again after."""
    for env_id, entry_point in BATCHED_ENTRY_POINTS.items():
        spec = gym.registry.get(env_id)
        if spec is None:
            gym.register(env_id, entry_point=entry_point, max_episode_steps=1000,
                         reward_threshold=_THRESHOLDS[env_id])
        elif spec.entry_point != entry_point:  # the rest of the package's spec stays
            gym.registry[env_id] = dataclasses.replace(spec, entry_point=entry_point)
    if ATLAS_ID not in gym.registry:
        gym.register(ATLAS_ID, entry_point="scn.envs.pybullet.atlas:AtlasForwardWalkBulletEnv",
                     max_episode_steps=1000)


@contextlib.contextmanager
def _stdout_to_devnull():
    """Send file descriptor 1 to /dev/null: PyBullet's C code prints 'argv[0]=' on stdout at
    every physics-client connection, which would corrupt our stdout (``--json`` output, CSV)."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


class FirstReset:
    """Mixin before a PyBullet env class (ours and the package's walkers): two fixes to its first
    reset, where the package connects its physics client and, for its walkers, loads the robot:

    * the connection prints ``argv[0]=`` on stdout from C; it is silenced;
    * a walker adds the floor to the robot's parts only after computing the first observation
      and potential, and every later ``calc_state`` averages the floor's position into the body
      position. The first step of the first episode would then see a spurious progress reward
      (and that episode would differ from the same seed's episode later): observation and
      potential are recomputed as every later reset computes them, so that an episode depends
      on its seed alone.
    """

    floor_in_parts: ClassVar[bool] = True
    """Whether the robot's parts take in the floor (the package's walkers; our Atlas keeps it
    apart, and needs the first fix only)."""

    def reset(self, *, seed=None, options=None):
        if getattr(self, "physicsClientId", 0) >= 0:
            return super().reset(seed=seed, options=options)
        with _stdout_to_devnull():
            obs, info = super().reset(seed=seed, options=options)
        if self.floor_in_parts:
            obs = self.robot.calc_state().astype(np.float32)
            self.potential = self.robot.calc_potential()
        return obs, info


__all__ = ["ATLAS_ID", "BATCHED_ENTRY_POINTS", "FETCH_COMMAND", "PAPER_NAMES", "ROBOSCHOOL_IDS",
           "FirstReset", "assets_root", "fetch_roboschool", "is_bullet_id", "register"]
