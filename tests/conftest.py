"""Shared fixtures: the JAX compilation cache of CLI subprocesses, the ``scn`` CLI as a
subprocess, SIGKILL at a given progress row, a tiny JAX-native env, and a script of
``scripts/`` loaded as a module."""

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import pytest

# Ray starts task workers at niceness 15; beside the other test worker (or any other job) the
# tests' Ray tasks would wait for CPU past their timeouts
os.environ.setdefault("RAY_worker_niceness", "0")

_CACHE_VARS = ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
               "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES")


@pytest.fixture(scope="session", autouse=True)
def _shared_jax_compile_cache(tmp_path_factory):
    """CLI subprocesses started by the tests share one persistent JAX compilation cache, so each
    distinct program compiles once per test session instead of once per process."""
    old = {k: os.environ.get(k) for k in _CACHE_VARS}
    os.environ.update(dict(zip(_CACHE_VARS, (str(tmp_path_factory.mktemp("jax-cache")), "0",
                                             "-1"), strict=True)))
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="module")
def script(request):
    """``scripts/NAME.py`` as a module, NAME being the test module's ``SCRIPT``."""
    name = request.module.SCRIPT
    spec = importlib.util.spec_from_file_location(
        name, Path(__file__).parents[1] / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_scn(*args: str, timeout: float = 300, env: dict | None = None):
    """``scn ARGS`` in a subprocess of this interpreter, output captured."""
    return subprocess.run([sys.executable, "-m", "scn.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture(scope="session")
def scn_cli():
    """``scn_cli("train", ...)`` runs the CLI in a subprocess (``timeout=``, ``env=``)."""
    return run_scn


def _sigkill_after_rows(cmd: list[str], out: Path, rows: int, timeout: float = 240) -> None:
    """Start ``cmd`` (a training run writing to ``out``), SIGKILL it once its progress.csv has
    ``rows`` data rows, and check that it had not finished."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + timeout
    progress = out / "progress.csv"
    while time.time() < deadline:
        if progress.exists() and progress.read_text().count("\n") >= rows + 1:
            break
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "summary.json").exists(), "the run finished before it could be killed"


@pytest.fixture(scope="session")
def sigkill_after_rows():
    """``sigkill_after_rows(cmd, out, rows)``: start ``cmd``, SIGKILL it after ``rows`` rows."""
    return _sigkill_after_rows


# -- a tiny JAX-native env -----------------------------------------------------------------------
POINT_MASS = "scn-test/PointMass-v0"


@pytest.fixture(scope="session")
def point_mass():
    """The id of a tiny JAX-native env with the functional API of ``scn.envs.driving``.

    A point mass on a line must reach the origin: state position and velocity, action =
    acceleration in [-1, 1], reward = -|x| per step, +10 and the episode ends within 0.05 of the
    origin at low speed; time limit ``max_steps``. Noise on the dynamics from a per-env key.
    """
    from scn.envs.jax_envs import register_jax_env

    register_jax_env(POINT_MASS, PointMass)
    return POINT_MASS


class State(NamedTuple):
    x: jax.Array
    v: jax.Array
    t: jax.Array
    key: jax.Array


class PointMass:
    obs_size, act_size, action_low, action_high, dt, max_steps = 3, 1, -1.0, 1.0, 0.1, 50

    def reset(self, key):
        key, sub = jax.random.split(key)
        x = jax.random.uniform(sub, (), minval=-2.0, maxval=2.0)
        s = State(x, jnp.float32(0.0), jnp.int32(0), key)
        return s, self._obs(s)

    def _obs(self, s):
        return jnp.stack([s.x, s.v, s.t / self.max_steps]).astype(jnp.float32)

    def step(self, s, action):
        a = jnp.clip(jnp.nan_to_num(action[0]), -1.0, 1.0)
        key, sub = jax.random.split(s.key)
        v = s.v + self.dt * a + 0.01 * jax.random.normal(sub)
        x = s.x + self.dt * v
        t = s.t + 1
        goal = (jnp.abs(x) < 0.05) & (jnp.abs(v) < 0.2)
        truncated = (t >= self.max_steps) & ~goal
        s = State(x, v, t, key)
        reward = -jnp.abs(x) + 10.0 * goal
        info = {"goal": goal, "crash": jnp.zeros((), bool), "truncated": truncated,
                "progress": -jnp.abs(x)}
        return s, self._obs(s), reward, goal | truncated, info

    def reset_batch(self, keys):
        return jax.vmap(self.reset)(keys)

    def step_batch(self, s, actions):
        return jax.vmap(self.step)(s, actions)

    def autoreset_step(self, s, action, key):
        s, obs, r, done, info = self.step(s, action)
        s0, obs0 = self.reset(key)
        s = jax.tree.map(lambda a, b: jnp.where(done, a, b), s0, s)
        return s, jnp.where(done, obs0, obs), r, done, info

    def autoreset_step_batch(self, s, actions, keys):
        return jax.vmap(self.autoreset_step)(s, actions, keys)


# -- the Atlas robot model (scn assets fetch roboschool) ------------------------------------------
_ROBOSCHOOL_ASSETS: dict[str, Path] = {}  # one download per test session


@pytest.fixture(scope="session")
def roboschool_assets(tmp_path_factory):
    """An asset cache holding the Atlas model, fetched from PyPI once per session (no network:
    the test fails, saying why); ``SCN_ASSETS_DIR`` points at it for the session."""
    from scn.envs.pybullet.assets import fetch_roboschool

    if "root" not in _ROBOSCHOOL_ASSETS:
        root = tmp_path_factory.mktemp("scn-assets")
        fetch_roboschool(root)  # a failed download raises ScnError: the test errors, loudly
        _ROBOSCHOOL_ASSETS["root"] = root
    old = os.environ.get("SCN_ASSETS_DIR")
    os.environ["SCN_ASSETS_DIR"] = str(_ROBOSCHOOL_ASSETS["root"])
    yield _ROBOSCHOOL_ASSETS["root"]
    if old is None:
        os.environ.pop("SCN_ASSETS_DIR", None)
    else:
        os.environ["SCN_ASSETS_DIR"] = old
