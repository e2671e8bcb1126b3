"""Policy spec strings (``scn-16``, ``mlp-64``, ``linear``, ``loco-16``, ``cnn-scn-8``).

Parsed here and nowhere else.

Grammar::

    spec   := ["cnn-"] body
    body   := "linear" | "loco" ["-" C] | ("mlp" | "scn") [D] "-" W ("x" W)*

A bare width ``W`` takes the paper's default depth for the trainer family, so that a spec
string names the network the paper trains:

* PPO / ACKTR: two hidden layers for both SCN and MLP (``scn-16`` = 16x16, ``mlp-64`` = 64x64);
* ES: one hidden layer for SCN (``scn-16`` = 16), two for MLP (``mlp-64`` = 64x64);
* on a Nature-CNN trunk (``cnn-`` prefix, Atari): one hidden layer for both (``cnn-mlp-512``,
  ``cnn-scn-8``), as in the paper's Atari section.

``WxW...`` gives the widths explicitly, and a depth ``D`` after the kind gives ``D`` layers of
width ``W`` (``mlp1-16``: one hidden layer of 16, ``scn3-64`` = ``scn-64x64x64``); either
overrides the default depth. ES's ablation MLP, the size of ES SCN-16's nonlinear stream, is
``mlp1-16``.

Case and surrounding whitespace do not matter: ``SCN-16`` is ``scn-16``. ``normalize_spec`` gives
the spelling that configs and run directory names record (lower case, as the user wrote it
otherwise: ``scn-16`` stays ``scn-16``, while ``PolicySpec.name`` spells out every width).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from scn.errors import ScnError

Algo = Literal["es", "ppo", "acktr"]
Kind = Literal["mlp", "scn", "linear", "loco"]
ALGOS: tuple[str, ...] = ("es", "ppo", "acktr")
DEFAULT_LOCO_COMPONENTS = 16
MAX_SIZE = 1_000_000
"""Largest width or number of sinusoids a spec may name."""

ACCEPTED = (
    "accepted: mlp-W, scn-W, explicit widths such as scn-32x32, a depth such as mlp1-16 (one "
    "hidden layer of 16), linear, loco or loco-C, each optionally prefixed with cnn- for image "
    "observations (e.g. cnn-scn-8)"
)
_WIDTHS = re.compile(r"[1-9][0-9]*(x[1-9][0-9]*)*")
_KIND = re.compile(r"(mlp|scn|loco)([1-9][0-9]*)?")


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec.

    Attributes:
        kind: ``mlp``, ``scn`` (nonlinear MLP stream without output bias + linear stream),
            ``linear`` (``K s + b``) or ``loco`` (Locomotor Net: sinusoids + linear stream).
        hidden: hidden-layer widths of the MLP or of SCN's nonlinear stream; ``()`` otherwise.
        components: number of sinusoids per action dimension (``loco`` only, else 0).
        cnn: whether a Nature-CNN trunk encodes image observations first.
    """

    kind: Kind
    hidden: tuple[int, ...] = ()
    components: int = 0
    cnn: bool = False

    @property
    def name(self) -> str:
        """Canonical spec string (``scn-16x16``, ``mlp1-16``), parseable back to this spec in
        every trainer family: a single hidden layer is written with its depth (``scn1-16``),
        except on a CNN trunk, whose default depth is one in every family (``cnn-scn-8``)."""
        if self.kind == "linear":
            body = "linear"
        elif self.kind == "loco":
            body = f"loco-{self.components}"
        elif len(self.hidden) == 1 and not self.cnn:
            body = f"{self.kind}1-{self.hidden[0]}"
        else:
            body = f"{self.kind}-" + "x".join(str(w) for w in self.hidden)
        return ("cnn-" if self.cnn else "") + body


def default_depth(kind: Kind, algo: Algo, cnn: bool) -> int:
    """Number of hidden layers a bare width ``kind-W`` gets (the paper's defaults)."""
    if cnn:
        return 1
    if algo == "es" and kind == "scn":
        return 1
    return 2


def parse_spec(text: str, algo: Algo) -> PolicySpec:
    """Parse a spec string for a trainer family.

    Raises:
        ScnError: for an unknown algo or a malformed spec, naming what is accepted.
    """
    if algo not in ALGOS:
        raise ScnError(f"unknown algo {algo!r}: accepted: {', '.join(ALGOS)}")
    raw = text.strip().lower()
    cnn = raw.startswith("cnn-")
    body = raw[4:] if cnn else raw
    if body == "linear":
        return PolicySpec("linear", cnn=cnn)
    if body == "loco":
        return PolicySpec("loco", components=DEFAULT_LOCO_COMPONENTS, cnn=cnn)
    head, sep, arg = body.partition("-")
    match = _KIND.fullmatch(head)
    if match is None:
        raise ScnError(f"unknown policy spec {text!r}: {ACCEPTED}")
    kind, depth = match.group(1), match.group(2)
    if depth is not None and (kind == "loco" or len(depth) > 3):
        raise ScnError(f"malformed policy spec {text!r}: a depth (mlp1-16) is for mlp and scn, "
                       f"at most 999 layers; {ACCEPTED}")
    if not sep or not arg:
        raise ScnError(f"malformed policy spec {text!r}: '{kind}-' needs a size; {ACCEPTED}")
    if not _WIDTHS.fullmatch(arg):
        raise ScnError(
            f"malformed policy spec {text!r}: sizes must be positive integers joined by 'x'; "
            f"{ACCEPTED}"
        )
    parts = arg.split("x")
    if any(len(w) > len(str(MAX_SIZE)) or int(w) > MAX_SIZE for w in parts):
        raise ScnError(f"malformed policy spec {text!r}: sizes must be at most {MAX_SIZE}; "
                       f"{ACCEPTED}")
    sizes = tuple(int(w) for w in parts)
    if kind == "loco":
        if len(sizes) != 1:
            raise ScnError(f"malformed policy spec {text!r}: loco takes one size, the number of "
                           f"sinusoids (loco-16); {ACCEPTED}")
        return PolicySpec("loco", components=sizes[0], cnn=cnn)
    if depth is not None:
        if len(sizes) != 1:
            raise ScnError(f"malformed policy spec {text!r}: give a depth with one width "
                           f"({kind}{depth}-{sizes[0]}) or explicit widths ({kind}-{arg}), not "
                           f"both; {ACCEPTED}")
        sizes = sizes * int(depth)
    elif len(sizes) == 1:
        sizes = sizes * default_depth(kind, algo, cnn)
    return PolicySpec(kind, hidden=sizes, cnn=cnn)


def normalize_spec(text: str) -> str:
    """The spelling of a spec string that configs and run directory names record: stripped and
    lower case (``" SCN-16"`` -> ``"scn-16"``); widths are not spelled out.

    Raises:
        ScnError: for a malformed spec, as ``parse_spec``.
    """
    parse_spec(text, "ppo")  # the grammar is the same for every family
    return text.strip().lower()
