"""Policy labels (``scn-16``, ``cnn-mlp-512``, ``linear``, ``pseudo-scn-16`` ...): family, trunk
and the order tables and legends list them in (SCN first, then MLP, wider first)."""

from __future__ import annotations

import re
from collections.abc import Sequence


def prefix(label: str) -> str:
    """``"cnn-"`` for a CNN-trunk label, else ``""``."""
    return "cnn-" if label.startswith("cnn-") else ""


def family(label: str) -> str:
    """``scn``, ``mlp``, ``linear``, ``loco`` ... of a policy label (ignoring a ``cnn-`` trunk)."""
    return label[len(prefix(label)):].split("-")[0]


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
