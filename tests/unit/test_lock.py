"""requirements.lock, the pinned environment ``scripts/setup.sh`` installs (docs/usage.md,
*Installing*): it pins the versions the docs name for the archive and satisfies pyproject.toml."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).parents[2]


def lock_pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        m = re.fullmatch(r"([A-Za-z0-9._-]+)==(\S+)", line.strip())
        if m:
            pins[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(2)
    return pins


def test_lock_pins_the_versions_the_docs_name_for_the_archive():
    pins = lock_pins()
    assert {k: pins.get(k) for k in ("mujoco", "jax", "jaxlib", "gymnasium")} == {
        "mujoco": "4.2.0", "jax": "0.10.2", "jaxlib": "0.10.2", "gymnasium": "1.4.0"}
    assert "torch" not in pins  # a benchmark peer, not part of the product


def test_lock_satisfies_pyproject_and_setup_installs_it():
    """Every dependency of the core and of the dev extra (with the extras it names) is pinned, at
    a version its range in pyproject.toml allows: a range changed without `scripts/lock.sh`
    fails here."""
    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    wanted, todo, seen = list(project["dependencies"]), ["dev"], set()
    while todo:
        extra = todo.pop()
        seen.add(extra)
        for spec in extras[extra]:
            req = Requirement(spec)
            if req.name == "scn":
                todo += [e for e in req.extras if e not in seen]
            else:
                wanted.append(spec)
    pins = lock_pins()
    for spec in wanted:
        req = Requirement(spec)
        name = re.sub(r"[-_.]+", "-", req.name).lower()
        assert name in pins, f"{spec} is not in requirements.lock: run scripts/lock.sh"
        assert req.specifier.contains(pins[name], prereleases=True), (spec, pins[name])
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert "-r requirements.lock" in setup and "--no-deps -e ." in setup
