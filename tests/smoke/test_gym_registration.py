"""Every env id of ours works through plain Gymnasium after ``import scn.envs``, in a fresh
interpreter that imported nothing else: ``gymnasium.make``, ``gymnasium.make_vec`` and
Gymnasium's ``check_env`` (Stable-Baselines3's too where it is installed), nothing printed on
stdout, and no simulator imported before an env of its needs it."""

import json
import os
import subprocess
import sys

PROBE = r"""
import json, sys
import scn.envs
import gymnasium as gym
from gymnasium.utils.env_checker import check_env

ours = sorted(i for i, s in gym.registry.items()
              if isinstance(s.entry_point, str) and s.entry_point.startswith("scn."))
loaded = sorted(m for m in ("pybullet", "pybullet_envs_gymnasium", "ale_py", "mujoco")
                if m in sys.modules)
try:
    from stable_baselines3.common.env_checker import check_env as sb3_check
except ImportError:
    sb3_check = None
checked = []
for env_id in ours:
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    if sb3_check is not None:
        sb3_check(env.unwrapped)
    env.close()
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
    vec.reset(seed=0)
    vec.step(vec.action_space.sample())
    vec.close()
    checked.append(env_id)
print("RESULT " + json.dumps({"ids": checked, "loaded_at_import": loaded,
                              "sb3": sb3_check is not None}))
"""


def test_every_scn_id_is_made_and_checked_by_plain_gymnasium(roboschool_assets):
    env = {**os.environ, "SCN_ASSETS_DIR": str(roboschool_assets)}
    res = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                         timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith("RESULT "), res.stdout  # nothing else
    result = json.loads(lines[0].removeprefix("RESULT "))
    assert {"scn/Merge-v1", "scn/UnprotectedLeftTurn-v1", "scn/AtlasForwardWalkBulletEnv-v0",
            "HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "HalfCheetahBulletEnv-v0",
            "AntBulletEnv-v0", "HumanoidBulletEnv-v0"} <= set(result["ids"])
    assert result["loaded_at_import"] == []  # string entry points: nothing imported early
    assert "argv[0]=" not in res.stdout


def test_a_walker_made_by_plain_gymnasium_is_the_batched_env_with_its_first_reset_fixed():
    """``gymnasium.make`` gives what ``scn.envs.make_env`` gives: the batched robot, and the first
    episode of a fresh env equal to the same seed's episode later (the floor fix)."""
    probe = r"""
import json
import numpy as np
import scn.envs
import gymnasium as gym
from scn.envs import make_env
a, b = gym.make("HopperBulletEnv-v0"), make_env("HopperBulletEnv-v0")
rng = np.random.default_rng(0)
acts = rng.uniform(-1, 1, (30, a.action_space.shape[0])).astype(np.float32)
def play(env, seed):
    obs = [env.reset(seed=seed)[0]]
    rews = []
    for act in acts:
        o, r, term, trunc, _ = env.step(act)
        obs.append(o); rews.append(r)
        if term or trunc:
            break
    return np.array(obs), np.array(rews)
first_a, first_b, again_a = play(a, 5), play(b, 5), play(a, 5)
print(json.dumps({"module": type(a.unwrapped).__module__,
                  "same_as_make_env": all(np.array_equal(x, y) for x, y in zip(first_a, first_b)),
                  "first_equals_later": all(np.array_equal(x, y)
                                            for x, y in zip(first_a, again_a))}))
"""
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out == {"module": "scn.envs.pybullet.batched", "same_as_make_env": True,
                   "first_equals_later": True}


def test_a_missing_extra_is_one_line_at_make_not_at_import():
    probe = r"""
import sys
sys.modules["pybullet_envs_gymnasium"] = None  # as if the roboschool extra were not installed
import scn.envs
import gymnasium as gym
from scn.errors import ScnError
try:
    gym.make("HopperBulletEnv-v0")
except ScnError as e:
    print("REFUSED " + str(e))
"""
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    line = res.stdout.strip()
    assert line.startswith("REFUSED ") and "\n" not in line
    assert "pip install 'scn[roboschool]'" in line
