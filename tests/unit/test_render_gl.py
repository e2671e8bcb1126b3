"""MuJoCo's headless OpenGL: the user's MUJOCO_GL kept, else the first of EGL and OSMesa that
works, else one error naming the packages; and the frame arithmetic of the films."""

from __future__ import annotations

import pytest

from scn.errors import ScnError
from scn.render import frames, gl


@pytest.fixture
def fresh(monkeypatch):
    """No backend chosen yet, no MUJOCO_GL / PYOPENGL_PLATFORM set (restored afterwards)."""
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    return monkeypatch


def test_the_first_working_backend_is_chosen_once(fresh):
    tried = []

    def works(backend):
        tried.append(backend)
        return backend == "osmesa"
    fresh.setattr(gl, "works", works)
    assert gl.mujoco_gl() == "osmesa" and gl.mujoco_gl() == "osmesa"
    assert tried == ["egl", "osmesa"]
    import os

    assert os.environ["MUJOCO_GL"] == "osmesa" and os.environ["PYOPENGL_PLATFORM"] == "osmesa"


def test_the_users_choice_is_kept_untried(fresh):
    fresh.setenv("MUJOCO_GL", "glfw")
    fresh.setattr(gl, "works", lambda b: pytest.fail("a set MUJOCO_GL is not probed"))
    assert gl.mujoco_gl() == "glfw"


def test_no_headless_backend_is_one_line_naming_the_packages(fresh):
    fresh.setattr(gl, "works", lambda b: False)
    with pytest.raises(ScnError) as e:
        gl.mujoco_gl()
    msg = str(e.value)
    assert "\n" not in msg and "libegl1" in msg and "libosmesa6" in msg and "MUJOCO_GL" in msg


def test_this_machine_has_a_headless_backend():
    """CI installs EGL (scripts/setup.sh): the probe finds it in a child process."""
    assert gl.works("egl") or gl.works("osmesa")


@pytest.mark.parametrize(("native", "fps", "stride"), [(20, 30, 1), (125, 30, 5), (125, 25, 5),
                                                       (60, 15, 4), (10, 30, 1), (20, 2, 10)])
def test_steps_are_skipped_to_keep_real_time(native, fps, stride):
    assert frames.stride(native, fps) == stride
    assert native / stride <= fps
