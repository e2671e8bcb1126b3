"""Headless OpenGL for MuJoCo's renderer: ``MUJOCO_GL`` chosen once per process.

Gymnasium's MuJoCo renderer reads ``MUJOCO_GL`` when it makes its context; with none set it
tries GLFW first, which needs a display. ``mujoco_gl`` keeps the user's ``MUJOCO_GL`` if there is
one, and otherwise picks the first of EGL and OSMesa that makes a context on this machine. Each
is tried in a child process: PyOpenGL binds its platform (``PYOPENGL_PLATFORM``) at its first
import, so a failed EGL attempt in this process would leave OSMesa unusable here. Neither
working is one ScnError naming the Debian packages that provide them.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

from scn.errors import ScnError

HEADLESS = ("egl", "osmesa")
"""Tried in this order: EGL (Mesa's software device or a GPU's), then OSMesa."""
PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri", "osmesa": "libosmesa6"}
"""The Debian packages that make each work without a display."""
_PROBE = ("import mujoco.{0} as gl; c = gl.GLContext(16, 16); c.make_current(); c.free()")
_chosen: str | None = None


def works(backend: str) -> bool:
    """Whether MuJoCo makes an OpenGL context with ``backend`` (in a child process)."""
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        with warnings.catch_warnings():  # JAX warns of any fork; this one execs at once
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            done = subprocess.run([sys.executable, "-c", _PROBE.format(backend)], env=env,
                                  capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def mujoco_gl() -> str:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM`` to match) for headless rendering and return
    it; raises ScnError when no headless backend works and the user set none."""
    global _chosen
    if _chosen is not None:
        return _chosen
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not backend:
        backend = next((b for b in HEADLESS if works(b)), "")
        if not backend:
            install = " or ".join(PACKAGES[b] for b in HEADLESS)
            raise ScnError("MuJoCo renders with headless OpenGL, and neither EGL nor OSMesa "
                           f"works on this machine: install one (Debian: apt-get install "
                           f"{install}), or set MUJOCO_GL")
        os.environ["MUJOCO_GL"] = backend
    if backend in HEADLESS:
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    _chosen = backend
    return backend
