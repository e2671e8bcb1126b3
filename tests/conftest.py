import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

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


def sigkill_after_rows(cmd: list[str], out: Path, rows: int, timeout: float = 240) -> None:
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
