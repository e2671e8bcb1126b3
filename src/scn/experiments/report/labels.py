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


def sweep_size(label: str) -> bool:
    """Whether a label is one of Table 1's sizes: ``scn-W`` / ``mlp-W`` (``cnn-`` trunk allowed),
    the paper's default depth at one width; not an explicit depth or widths list such as the
    ES ablation's ``mlp1-16``, which is no candidate for "best of family"."""
    return re.fullmatch(r"(cnn-)?(scn|mlp)-[1-9][0-9]*", label) is not None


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


# the paper's Roboschool task names (scn.envs.pybullet.PAPER_NAMES, repeated so that a report
# imports no env code); our MuJoCo ids drop only the version (Hopper-v5 -> Hopper)
_ROBOSCHOOL_TASKS = {"HopperBulletEnv-v0": "Hopper", "Walker2DBulletEnv-v0": "Walker2d",
                     "HalfCheetahBulletEnv-v0": "HalfCheetah", "AntBulletEnv-v0": "Ant",
                     "HumanoidBulletEnv-v0": "Humanoid",
                     "scn/AtlasForwardWalkBulletEnv-v0": "AtlasForwardWalk"}
_MUJOCO_V5 = re.compile(r"^(HalfCheetah|Hopper|Humanoid|Walker2d|Swimmer|Ant)-v5$")


def task_name(env_id: str) -> str:
    """The paper's name of a task (Table 1's rows: ``Hopper``, ``Roboschool Hopper``); other ids
    as they are."""
    if env_id in _ROBOSCHOOL_TASKS:
        return f"Roboschool {_ROBOSCHOOL_TASKS[env_id]}"
    m = _MUJOCO_V5.match(env_id)
    return m.group(1) if m else env_id
