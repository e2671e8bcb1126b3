"""The Atlas robot model: fetched from Roboschool's wheel on PyPI into a user cache.

Roboschool's Atlas (``atlas_v4_with_multisense.urdf`` with its meshes) is in no maintained
package. Its last wheels on PyPI still hold it, so ``scn assets fetch roboschool`` has pip
download one (``pip download``: nothing is installed), checks the wheel's SHA-256, and extracts
only the two model folders the URDF reads (``atlas_description/`` and the head's
``multisense_sl_description/``) into the cache. The extraction is built in a temporary folder
beside the final one and renamed into place, so a killed fetch leaves no half-written cache.

Cache location: ``$SCN_ASSETS_DIR`` if set, else ``$XDG_CACHE_HOME/scn/assets``, else
``~/.cache/scn/assets``; the model lives in its ``roboschool-1.0.34/`` folder.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from scn.errors import ScnError

WHEEL_VERSION = "1.0.34"
WHEEL_NAME = f"roboschool-{WHEEL_VERSION}-cp36-cp36m-manylinux1_x86_64.whl"
WHEEL_SHA256 = "785c2862afc13f9f6420ea5124baf9fc0fdea27fde4f17f049a8ce101bf05b35"
"""SHA-256 of WHEEL_NAME as served by PyPI (measured on 2026-12-15; 44,504,274 bytes)."""

# the wheel's folders the URDF needs (its head mesh is in the multisense package)
_MEMBERS = ("roboschool/models_robot/atlas_description/",
            "roboschool/models_robot/multisense_sl_description/")
_MODELS_PREFIX = "roboschool/models_robot/"
ATLAS_URDF = "atlas_description/urdf/atlas_v4_with_multisense.urdf"
"""The URDF, relative to ``model_dir()``."""

FETCH_COMMAND = "scn assets fetch roboschool"


def assets_root() -> Path:
    """The user cache folder for downloaded assets (see the module docstring)."""
    if os.environ.get("SCN_ASSETS_DIR"):
        return Path(os.environ["SCN_ASSETS_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "scn" / "assets"


def model_dir(root: Path | None = None) -> Path:
    """The folder holding ``atlas_description/`` and ``multisense_sl_description/``."""
    return (root or assets_root()) / f"roboschool-{WHEEL_VERSION}"


def atlas_urdf(root: Path | None = None) -> Path:
    """Path of the Atlas URDF in the cache; a one-line ScnError naming the fetch command when
    the cache lacks it or holds a file that is not a URDF (a corrupt or foreign cache)."""
    path = model_dir(root) / ATLAS_URDF
    if not path.is_file():
        raise ScnError(f"the Atlas robot model is not in the asset cache ({path} is missing): "
                       f"run '{FETCH_COMMAND}' (set SCN_ASSETS_DIR to use another cache folder)")
    try:
        head = path.read_bytes()[:4096].decode("utf-8")
    except (OSError, UnicodeDecodeError):
        head = ""
    if "<robot" not in head:
        raise ScnError(f"the asset cache holds a corrupt Atlas model ({path} is not a URDF): "
                       f"delete {model_dir(root)} and run '{FETCH_COMMAND}'")
    return path


def sha256_of(path: Path) -> str:
    """Hex SHA-256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def download_wheel(dest: Path) -> Path:
    """``pip download`` the Roboschool wheel into ``dest`` (no install, no dependencies)."""
    cmd = [sys.executable, "-m", "pip", "download", f"roboschool=={WHEEL_VERSION}", "--no-deps",
           "--only-binary=:all:", "--python-version", "3.6", "--platform", "manylinux1_x86_64",
           "--implementation", "cp", "--abi", "cp36m", "--disable-pip-version-check", "-q",
           "-d", str(dest)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wheel = dest / WHEEL_NAME
    if proc.returncode != 0 or not wheel.is_file():
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise ScnError(f"could not download {WHEEL_NAME} from PyPI with pip ({last})")
    return wheel


def extract_models(wheel: Path, root: Path) -> Path:
    """Check the wheel's hash and move its model folders into ``model_dir(root)`` atomically."""
    digest = sha256_of(wheel)
    if digest != WHEEL_SHA256:
        raise ScnError(f"{wheel.name} has SHA-256 {digest}, expected {WHEEL_SHA256}; "
                       f"refusing to use it")
    final = model_dir(root)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=root))
    try:
        with zipfile.ZipFile(wheel) as zf:
            for info in zf.infolist():
                if info.is_dir() or not info.filename.startswith(_MEMBERS):
                    continue
                rel = Path(info.filename[len(_MODELS_PREFIX):])
                if rel.is_absolute() or ".." in rel.parts:
                    raise ScnError(f"{wheel.name} holds an unsafe path {info.filename!r}")
                out = tmp / rel
                out.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(out, "wb") as dst:
                    shutil.copyfileobj(src, dst)
        if not (tmp / ATLAS_URDF).is_file():
            raise ScnError(f"{wheel.name} has no {ATLAS_URDF}")
        # a previous (possibly corrupt) cache is replaced, never merged
        if final.exists():
            old = root / f".{final.name}.old-{os.getpid()}"
            final.rename(old)
            shutil.rmtree(old, ignore_errors=True)
        tmp.rename(final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def fetch_roboschool(root: Path | None = None, wheel: Path | None = None) -> Path:
    """Download (unless ``wheel`` is given), verify and extract the Atlas model; returns the
    model folder. Idempotent: a valid cache is replaced by a fresh extraction."""
    root = root or assets_root()
    root.mkdir(parents=True, exist_ok=True)  # an unwritable cache fails before the download
    if wheel is not None:
        return extract_models(wheel, root)
    with tempfile.TemporaryDirectory(prefix="scn-wheel-") as d:
        return extract_models(download_wheel(Path(d)), root)
