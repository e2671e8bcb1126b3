"""What a run was made with: the software and the machine, as ``config.json``'s ``environment``.

The same code and seed give other numbers under another MuJoCo, JAX or NumPy, or on a CPU whose
XLA target has other instructions (FMA, wider vectors): docs/usage.md (*What a run records*)
has a short PPO run that ends 15 apart under two MuJoCo releases. A run therefore records, next
to its settings, the versions of what computes its numbers and the CPU they ran on, so that a
rerun that differs can be told apart: ours, a library's or the host's. ``scn verify`` replays a
run and names the entries that differ from the recorded ones.

Every entry is cheap to read: versions come from the installed distributions' metadata
(``importlib.metadata``, no simulator is imported), the CPU from ``/proc/cpuinfo``. Entries
are strings, or None for a package that is not installed (so the record says it was looked
for) and for what this machine does not say.
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import re
import sys
from typing import Any

PACKAGES = ("jax", "jaxlib", "numpy", "scipy", "numba", "flax", "optax", "kfac-jax", "gymnasium",
            "mujoco", "pybullet", "ale-py", "envpool")
"""The distributions whose versions a run records: those that compute its numbers (scipy ships
the OpenBLAS that jaxlib's CPU LAPACK calls run on; numba compiles the host kernels)."""

ENV_VARS = {"xla_flags": "XLA_FLAGS", "openblas_coretype": "OPENBLAS_CORETYPE"}
"""Settings from the environment that change the numbers: XLA's flags (``--xla_cpu_max_isa``,
fast math) and the OpenBLAS kernel forced on some hosts."""

XLA_ISAS = (("SSE4_2", ("sse4_2",)), ("AVX", ("avx",)), ("AVX2", ("avx2", "fma")),
            ("AVX512", ("avx512f",)), ("AVX512_VNNI", ("avx512_vnni",)),
            ("AVX512_BF16", ("avx512_bf16",)), ("AMX", ("amx_bf16", "amx_int8")),
            ("AMX_FP16", ("amx_fp16",)))
"""XLA:CPU's ``--xla_cpu_max_isa`` levels, lowest first, with the ``/proc/cpuinfo`` flags each
needs on top of the ones before."""

ORDER = ("python", *PACKAGES, "platform", "cpu", "cpu_count", "cpu_isa", *ENV_VARS)
"""The record's entries in the order they are shown (``config.json`` sorts them)."""

KEY = "environment"
"""The record's key in ``config.json``."""
RESUMED = "resumed_environments"
"""``config.json``'s list of the other environments a run was resumed in (``scn.rundir``)."""


def environment() -> dict[str, Any]:
    """This process's record: Python, the package versions, the platform, the CPU and the ISA
    XLA:CPU compiles for, the environment variables of ``ENV_VARS``."""
    env = {name: os.environ.get(var) for name, var in ENV_VARS.items()}
    return {"python": platform.python_version(), **_versions(), **_machine(),
            "cpu_isa": xla_cpu_isa(_cpu_flags(), env["xla_flags"]), **env}


@functools.cache
def _versions() -> dict[str, str | None]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


@functools.cache
def _machine() -> dict[str, Any]:
    libc = " ".join(platform.libc_ver()).strip()
    return {"platform": " ".join(p for p in (sys.platform, platform.machine(), libc) if p),
            "cpu": _cpuinfo_field("model name") or platform.processor() or None,
            "cpu_count": str(os.cpu_count())}


@functools.cache
def _cpuinfo() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return f.read()
    except OSError:
        return ""


def _cpuinfo_field(name: str) -> str | None:
    m = re.search(rf"^{re.escape(name)}\s*:\s*(.*)$", _cpuinfo(), re.MULTILINE)
    return m.group(1).strip() if m else None


def _cpu_flags() -> frozenset[str]:
    return frozenset((_cpuinfo_field("flags") or "").split())


def xla_cpu_isa(flags: frozenset[str], xla_flags: str | None) -> str | None:
    """The highest XLA:CPU ISA level the CPU ``flags`` allow, capped by ``--xla_cpu_max_isa``
    in ``xla_flags``: what XLA compiles the run's programs for. None when the CPU names none of
    the levels (not x86, or no ``/proc/cpuinfo``)."""
    names = [name for name, _ in XLA_ISAS]
    level = -1
    for i, (_, needs) in enumerate(XLA_ISAS):
        if not flags.issuperset(needs):
            break
        level = i
    m = re.search(r"--xla_cpu_max_isa=(\w+)", xla_flags or "")
    if m and m.group(1).upper() in names:
        level = min(level, names.index(m.group(1).upper()))
    return names[level] if level >= 0 else None


def environment_diff(stored: dict[str, Any] | None, current: dict[str, Any]) -> list[str]:
    """``KEY A there, B now`` for each entry of two records that differs (a key one of them
    lacks counts as None); empty when ``stored`` is None (not recorded: nothing to compare)."""
    if not isinstance(stored, dict):
        return []
    keys = _ordered([*current, *stored])
    return [f"{k} {_show(k, stored.get(k))} there, {_show(k, current.get(k))} now"
            for k in keys if stored.get(k) != current.get(k)]


def _ordered(keys: list[str]) -> list[str]:
    """``keys`` once each, ``ORDER``'s first, then the others as they come."""
    known = [k for k in ORDER if k in keys]
    return known + [k for k in dict.fromkeys(keys) if k not in ORDER]


def _show(key: str, value: Any) -> str:
    if value is None:
        return "not installed" if key in PACKAGES else "none"
    return str(value)


def describe(record: dict[str, Any] | None) -> str:
    """One line, ``python 3.11.7, jax 0.10.2, ..., cpu AMD EPYC, cpu_count 2, cpu_isa AVX2``;
    the entries that are None (packages not installed, variables not set) are left out."""
    if not isinstance(record, dict):
        return "not recorded (the run predates the record)"
    return ", ".join(f"{k} {record[k]}" for k in _ordered(list(record))
                     if record[k] is not None)
