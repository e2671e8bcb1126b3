"""The batched PyBullet robots (``scn.envs.pybullet.batched``, Atlas's ``BatchedAtlasRobot``)
play exactly what the per-joint ones play, and are what ``make_env`` and the vector envs build."""

from __future__ import annotations

import numpy as np
import pytest

from scn.envs import make_env
from scn.envs.pybullet import ROBOSCHOOL_IDS
from scn.envs.pybullet.batched import BatchedWalker
from scn.envs.vector import GymnasiumEnvs

STEPS = 1000


def _play(env, actions: list[np.ndarray]) -> list[tuple]:
    """Everything an episode loop sees, with the reward terms, through falls and resets."""
    obs, _ = env.reset(seed=5)
    seen = [("reset", obs)]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        seen.append((obs, reward, terminated, truncated, list(env.unwrapped.rewards)))
        if terminated or truncated:
            obs, _ = env.reset()
            seen.append(("reset", obs))
    return seen


def _actions(shape: tuple[int, ...]) -> list[np.ndarray]:
    """Uniform in [-2, 2], half of them beyond [-1, 1] (raw Gaussian samples reach the env when
    PPO does not clip); float32 and float64 in turn (the Humanoid's torques depend on it)."""
    rng = np.random.default_rng(48)
    raw = rng.uniform(-2, 2, (STEPS, *shape))
    return [a.astype(np.float32) if t % 2 else a for t, a in enumerate(raw)]


@pytest.mark.parametrize("env_id", ROBOSCHOOL_IDS)
def test_batched_robot_plays_the_same_trajectory(env_id, roboschool_assets):
    """Equal to the bit, not within a tolerance: each batched call returns the doubles the
    per-joint calls return (the same actual-state request of the physics server, read for
    several joints or links at once), the torques reach PyBullet as the same doubles (the
    same IEEE operations in the same order, the Humanoid's float32 rounding included), and
    the observation is computed with the same NumPy operations on the same values. A
    difference of one ulp anywhere would grow over 1000 chaotic steps, so exact equality is also
    the sensitive check."""
    new, old = make_env(env_id), make_env(f"{env_id}@batched=False")
    assert isinstance(new.unwrapped.robot, BatchedWalker)
    assert not isinstance(old.unwrapped.robot, BatchedWalker)
    actions = _actions(new.action_space.shape)
    batched, reference = _play(new, actions), _play(old, actions)
    assert len(batched) == len(reference)
    resets = sum(isinstance(s[0], str) for s in reference) - 1
    assert resets >= 1  # the sequence goes through a fall or the time limit
    for t, (x, y) in enumerate(zip(batched, reference, strict=True)):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(np.asarray(u), np.asarray(v), err_msg=f"entry {t}")
    new.close()
    old.close()


def test_batched_robots_are_the_default(roboschool_assets):
    for env_id in ROBOSCHOOL_IDS:
        env = make_env(env_id)
        assert isinstance(env.unwrapped.robot, BatchedWalker), env_id
        env.close()
    envs = GymnasiumEnvs("HopperBulletEnv-v0", 2, seed=0)
    assert all(isinstance(e.unwrapped.robot, BatchedWalker) for e in envs.envs)
    envs.close()
