"""Parameters: exact counts, and save / load of a trained policy (ES's flat vector: layout.py).

A policy file is one msgpack document (written atomically)::

    {"format": "scn-policy", "version": 1, "scn_version": ..., "spec": "scn-16x16",
     "algo": "ppo", "obs_shape": [17], "action": {...}, "params": {...},
     "obs_norm": {"mean", "var", "count"[, "min_var"]} | None, "obs_clip": 10.0,
     "metadata": {...},
     "sha256": hex digest of the msgpack of the rest}

``min_var`` is there for ES policies, whose normaliser floors the variance (es-starter's std
floor, ``scn.running_stats.floored_stddev``); without it the std is VecNormalize's
``sqrt(var + 1e-8)``. A file whose checksum does not match is refused; files written before
the checksum (no ``sha256``) load unverified (``scn.fileio.load_checked``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

import scn
from scn.errors import ScnError
from scn.fileio import ChecksumError, atomic_write, dump_checked, load_checked
from scn.policies.inference import InferencePolicy
from scn.policies.modules import LOG_STD
from scn.policies.policy import ActionSpace, Params, Policy, make_policy
from scn.policies.specs import parse_spec
from scn.running_stats import RunningMeanStd

FORMAT = "scn-policy"
VERSION = 1
KEYS = ("format", "version", "scn_version", "spec", "algo", "obs_shape", "action", "params",
        "obs_norm", "obs_clip", "metadata")


@dataclass(frozen=True)
class ParamCount:
    """Exact counts: ``network`` excludes the Gaussian log-std vector, ``log_std`` counts it."""

    network: int
    log_std: int

    @property
    def total(self) -> int:
        return self.network + self.log_std


def count_params(policy: Policy) -> ParamCount:
    """Count params from shapes alone (no arrays are allocated)."""
    shapes = jax.eval_shape(policy.init, jax.random.key(0))["params"]
    sizes = {k: sum(int(np.prod(x.shape)) for x in jax.tree.leaves(v)) for k, v in shapes.items()}
    log_std = sizes.pop(LOG_STD, 0)
    return ParamCount(sum(sizes.values()), log_std)


def count_value_head(policy: Policy) -> int | None:
    """Parameters of a CNN policy's value head on its shared trunk (PPO's Atari critic:
    ``scn.policies.CnnValueHead``); None for vector policies (their critic is a network apart)."""
    if not policy.spec.cnn or policy.algo == "es":
        return None
    from scn.policies.policy import make_value_head

    head = make_value_head(policy.spec)

    def init():
        params = policy.init(jax.random.key(0))
        _, conv, hidden = policy.apply_features(params, jax.numpy.zeros((1, *policy.obs_shape),
                                                                        jax.numpy.uint8))
        return head.init(jax.random.key(1), conv, hidden)

    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(jax.eval_shape(init)))


def save_policy(path: str | os.PathLike, policy: Policy, params: Params,
                obs_norm: RunningMeanStd | None = None, obs_clip: float = 10.0,
                metadata: dict[str, Any] | None = None,
                obs_min_var: float | None = None) -> None:
    """Write params + spec + spaces + observation-normaliser state to one file, atomically."""
    norm = None if obs_norm is None else obs_norm.to_dict()
    if norm is not None and obs_min_var is not None:
        norm["min_var"] = float(obs_min_var)
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "scn_version": scn.__version__,
        "spec": policy.spec.name,
        "algo": policy.algo,
        "obs_shape": list(policy.obs_shape),
        "action": policy.action.to_dict(),
        "params": jax.tree.map(np.asarray, params),
        "obs_norm": norm,
        "obs_clip": float(obs_clip),
        "metadata": metadata or {},
    }
    atomic_write(path, dump_checked(doc))


def read_policy_file(path: str | os.PathLike) -> tuple[Policy, Params, RunningMeanStd | None, dict]:
    """Parse a policy file into ``(policy, params, obs_norm, doc)``.

    Raises:
        ScnError: missing, truncated, corrupt (checksum) or foreign file.
    """
    path = Path(path)
    if not path.is_file():
        raise ScnError(f"policy file {path} does not exist")
    try:
        doc, _ = load_checked(path.read_bytes(), KEYS)
        if doc.get("format") != FORMAT:
            raise ValueError("not an scn policy file")
        if doc["version"] > VERSION:
            raise ValueError(f"written by a newer scn (file version {doc['version']})")
        policy = make_policy(parse_spec(doc["spec"], doc["algo"]), doc["algo"],
                             tuple(doc["obs_shape"]), ActionSpace.from_dict(doc["action"]))
        template = jax.eval_shape(policy.init, jax.random.key(0))
        params = serialization.from_state_dict(template, doc["params"])
        if jax.tree.map(np.shape, params) != jax.tree.map(lambda x: tuple(x.shape), template):
            raise ValueError("parameter shapes do not match the spec")
    except ScnError:
        raise
    except ChecksumError as e:
        raise ScnError(f"policy file {path} is corrupt ({e}); train it again or restore a "
                       "copy") from e
    except Exception as e:  # msgpack / key / shape errors all mean the same to the user
        raise ScnError(f"{path} is not a valid scn policy file ({type(e).__name__}: {e})") from e
    norm = None if doc["obs_norm"] is None else RunningMeanStd.from_dict(doc["obs_norm"])
    return policy, params, norm, doc


def load_policy(path: str | os.PathLike) -> InferencePolicy:
    """Load a policy file as a numpy-in / numpy-out ``InferencePolicy``."""
    policy, params, norm, doc = read_policy_file(path)
    prev_obs = bool((doc.get("metadata") or {}).get("prev_obs", False))  # ACKTR (continuous)
    return InferencePolicy(policy, params, norm, doc["obs_clip"], obs_min_var(doc),
                           prev_obs=prev_obs)


def obs_min_var(doc: dict) -> float | None:
    """The variance floor of a policy file's normaliser (ES), or None (VecNormalize's std)."""
    norm = doc.get("obs_norm")
    return None if norm is None or norm.get("min_var") is None else float(norm["min_var"])
