"""Policy labels (``scn-16``, ``cnn-mlp-512``, ``linear``, ``pseudo-scn-16`` ...): family, trunk
and the order tables and legends list them in (SCN first, then MLP, wider first)."""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

from scn.errors import ScnError
from scn.policies.specs import parse_spec
from scn.trainers import get_trainer


def prefix(label: str) -> str:
    """``"cnn-"`` for a CNN-trunk label, else ``""``."""
    return "cnn-" if label.startswith("cnn-") else ""


def family(label: str) -> str:
    """``scn``, ``mlp``, ``linear``, ``loco`` ... of a policy label (ignoring a ``cnn-`` trunk and
    a depth: ``mlp1-16`` is an ``mlp``)."""
    return label[len(prefix(label)):].split("-")[0].rstrip("0123456789")


def ablation_mlp(scn_label: str, algo: str, labels: Iterable[str]) -> str:
    """The label among ``labels`` of the ablation MLP of an SCN: the MLP with exactly the hidden
    layers of its nonlinear stream in the trainer's family (``scn-16`` under ES: ``mlp1-16``;
    under PPO: ``mlp-16``). Falls back to the same-width label ``mlp-W`` for unparseable labels.
    """
    same_width = scn_label.replace("scn", "mlp", 1)
    try:
        fam = get_trainer(algo.removesuffix("-theta")).policy_family
        target = parse_spec(scn_label, fam)
        for label in labels:
            if family(label) == "mlp" and prefix(label) == prefix(scn_label):
                spec = parse_spec(label, fam)
                if spec.hidden == target.hidden:
                    return label
    except ScnError:
        pass
    return same_width


def policy_order(label: str) -> tuple:
    """Sort key: by family (scn, mlp, linear, loco, others, pseudo), trunk, widest first."""
    rank = {"scn": 0, "mlp": 1, "linear": 2, "loco": 3, "pseudo": 5}.get(family(label), 4)
    widths = tuple(-int(w) for w in re.findall(r"\d+", label))
    return (rank, prefix(label), widths, label)


def span(values: Sequence[int]) -> str:
    """``"a"`` or ``"lo-hi"`` of some counts; ``""`` for none."""
    v = sorted(set(values))
    if not v:
        return ""
    return str(v[0]) if len(v) == 1 else f"{v[0]}-{v[-1]}"
