import os
import signal
import subprocess
import time
from pathlib import Path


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
