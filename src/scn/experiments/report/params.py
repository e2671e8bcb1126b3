"""Network parameter counts for the training table (the paper compares policies by size too)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from scn import rundir
from scn.errors import ScnError
from scn.experiments.report.load import Key, Run


def _counts_from_files(runs: list[Run], root: Path) -> tuple[dict[Key, int], dict[str, Any]]:
    """Counts from the runs' policy files (finished runs first), and each env's spaces."""
    from scn.policies import ActionSpace, count_params, read_policy_file

    counts: dict[Key, int] = {}
    spaces: dict[str, Any] = {}
    for r in sorted(runs, key=lambda r: r.status != "finished"):
        f = root / r.rel / rundir.POLICY
        if r.key in counts or not f.is_file():
            continue
        try:
            policy, _, _, doc = read_policy_file(f)
        except ScnError:
            continue
        counts[r.key] = count_params(policy).network
        spaces.setdefault(r.env_id, (tuple(doc["obs_shape"]), ActionSpace.from_dict(doc["action"])))
    return counts, spaces


def _env_spaces(env_id: str) -> Any:
    try:
        from scn.envs import env_spaces

        return env_spaces(env_id)
    except Exception:  # unknown id or simulator not installed: no count, not an error
        return None


def _count_built(key: Key, spaces: Any) -> int | None:
    from scn.policies import count_params, make_policy

    _, algo, policy = key
    try:
        return None if spaces is None else count_params(make_policy(policy, algo, *spaces)).network
    except Exception:  # a label that is not a spec (e.g. pseudo-...)
        return None


def param_counts(runs: list[Run], keys: Iterable[Key], root: Path) -> dict[Key, int | None]:
    """Network parameter counts (Gaussian log-std excluded) per key: from a run's policy file,
    else built from the env's spaces (another run's policy file, else the simulator); None if
    neither is to be had."""
    counts, spaces = _counts_from_files(runs, root)
    out: dict[Key, int | None] = {}
    for key in keys:
        if key in counts:
            out[key] = counts[key]
            continue
        if key[0] not in spaces:
            spaces[key[0]] = _env_spaces(key[0])
        out[key] = _count_built(key, spaces[key[0]])
    return out
