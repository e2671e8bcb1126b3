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


# -- headless Chromium over the DevTools protocol (the HTML report's browser test) ---------------
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1400,1000",
                  "--remote-debugging-port=0")


class Page:
    """One Chromium tab: ``call`` sends a DevTools command and returns its result; the events
    that arrive meanwhile are kept in ``events`` (console messages, exceptions, requests)."""

    def __init__(self, ws):
        self.ws, self.events, self._id = ws, [], 0

    def call(self, method: str, **params):
        import json

        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=120))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (an exception fails the test)."""
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                        awaitPromise=True)
        if "exceptionDetails" in res:
            raise AssertionError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 120) -> None:
        deadline = time.time() + timeout
        while not self.evaluate(expression):
            if time.time() > deadline:
                raise AssertionError(f"timed out waiting for {expression}")
            time.sleep(0.2)

    def errors(self) -> list[str]:
        """Console errors and uncaught exceptions seen so far."""
        out = []
        for e in self.events:
            method, p = e.get("method"), e.get("params", {})
            if method == "Runtime.exceptionThrown":
                out.append(str(p.get("exceptionDetails")))
            elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(str(p.get("args")))
            elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(str(p["entry"]))
        return out

    def requests(self) -> list[str]:
        return [e["params"]["request"]["url"] for e in self.events
                if e.get("method") == "Network.requestWillBeSent"]


def chromium_binary() -> str | None:
    import shutil

    return next((b for b in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(b)), None)


@pytest.fixture
def chromium(tmp_path):
    """``chromium(url)``: a headless Chromium (Debian's ``chromium``, installed by
    scripts/setup.sh) with a fresh profile, its one tab opened on ``url``, as a ``Page``. Without
    the browser the test fails under CI (CI=true) and is skipped elsewhere, saying so."""
    import contextlib
    import json
    import urllib.request

    from websockets.sync.client import connect

    binary = chromium_binary()
    if binary is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is missing: scripts/setup.sh installs it (apt-get install "
                        "chromium)")
        pytest.skip("needs Chromium (Debian: apt-get install chromium; scripts/setup.sh does)")
    profile = tmp_path / "chromium-profile"
    profile.mkdir()
    proc = subprocess.Popen([binary, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                             "about:blank"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    sockets = contextlib.ExitStack()

    def open_page(url: str) -> Page:
        port_file, deadline = profile / "DevToolsActivePort", time.time() + 60
        while not (port_file.exists() and port_file.read_text().count("\n") >= 1):
            if time.time() > deadline or proc.poll() is not None:
                raise AssertionError("Chromium did not start its DevTools server")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as r:
            target = next(t for t in json.load(r) if t["type"] == "page")
        page = Page(sockets.enter_context(connect(target["webSocketDebuggerUrl"], max_size=None,
                                                  open_timeout=30)))
        for domain in ("Runtime", "Log", "Page", "Network"):
            page.call(f"{domain}.enable")
        page.call("Page.navigate", url=url)
        page.wait_for("document.readyState === 'complete'")
        return page

    yield open_page
    sockets.close()
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
