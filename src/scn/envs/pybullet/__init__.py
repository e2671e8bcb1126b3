"""The Roboschool family on PyBullet: ``pybullet-envs-gymnasium``'s locomotion tasks and our
``scn/AtlasForwardWalkBulletEnv-v0`` (``scn.envs.pybullet.atlas``).

The package's walkers keep Roboschool's robots, observations and reward code on PyBullet; the
paper's six Roboschool v1 tasks map to ``ROBOSCHOOL_IDS``. Nothing here imports pybullet at module
import time: the family (``scn.envs.make``) calls ``register`` once an id of it is used.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys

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


def register() -> None:
    """Register the package's ids (its import does), point them at our batched envs, and
    register the Atlas id; idempotent."""
    import pybullet_envs_gymnasium  # noqa: F401  (registers HopperBulletEnv-v0, ...)

    for env_id, entry_point in BATCHED_ENTRY_POINTS.items():
        spec = gym.registry[env_id]
        if spec.entry_point != entry_point:  # the rest of the package's spec stays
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


class FirstReset(gym.Wrapper):
    """Two fixes to the first reset of a PyBullet env, where the package connects its physics
    client and, for its walkers, loads the robot:

    * the connection prints on stdout from C; it is silenced;
    * a walker adds the floor to the robot's parts only after computing the first observation
      and potential, and every later ``calc_state`` averages the floor's position into the body
      position. The first step of the first episode would then see a spurious progress reward
      (and that episode would differ from the same seed's episode later): observation and
      potential are recomputed as every later reset computes them, so that an episode depends
      on its seed alone.
    """

    def reset(self, **kwargs):
        u = self.env.unwrapped
        if getattr(u, "physicsClientId", 0) >= 0:
            return self.env.reset(**kwargs)
        with _stdout_to_devnull():
            obs, info = self.env.reset(**kwargs)
        if hasattr(u, "stadium_scene") and hasattr(u.robot, "calc_state") and \
                not hasattr(u, "floor"):  # a package walker (our Atlas keeps the floor apart)
            obs = u.robot.calc_state().astype(np.float32)
            u.potential = u.robot.calc_potential()
        return obs, info


def wrap(env: gym.Env) -> gym.Env:
    """What every env of the family gets."""
    return FirstReset(env)


__all__ = ["ATLAS_ID", "BATCHED_ENTRY_POINTS", "FETCH_COMMAND", "PAPER_NAMES", "ROBOSCHOOL_IDS",
           "FirstReset", "assets_root", "fetch_roboschool", "is_bullet_id", "register", "wrap"]
