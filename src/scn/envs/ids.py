"""Env ids with Gymnasium keyword arguments: ``Ant-v5@include_cfrc_ext_in_observation=False``.

Everything in ``scn`` names an env by one string (run specs, sweep cells, run directories,
``config.json``, reports, ES workers), so the keyword arguments of ``gymnasium.make`` travel
inside it: ``ENV_ID@KEY=VALUE,KEY=VALUE``. A value is a Python literal (``False``, ``0.5``,
``(-1.0, 1.0)``; JSON's ``true``, ``false`` and ``null`` too) or else a bare string.
``canonical_env_id`` sorts the keys and writes each value one way, so one variant has one name,
and that name is its run directory and its label in reports.
"""

from __future__ import annotations

import ast
import re
from typing import Any

from scn.errors import ScnError

SEPARATOR = "@"
_JSON_WORDS = {"true": True, "false": False, "null": None}
# a comma starts a new argument only before "KEY=", so tuple values may hold commas
_NEXT_ARG = re.compile(r",(?=\s*[A-Za-z_]\w*\s*=)")


def _value(text: str) -> Any:
    if text in _JSON_WORDS:
        return _JSON_WORDS[text]
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def split_env_id(env_id: str) -> tuple[str, dict[str, Any]]:
    """(the Gymnasium id, its keyword arguments); a ScnError for a malformed argument list."""
    base, sep, args = env_id.partition(SEPARATOR)
    if not sep:
        return env_id, {}
    if not base:
        raise ScnError(f"{env_id!r} names no env before {SEPARATOR!r}")
    kwargs: dict[str, Any] = {}
    for arg in _NEXT_ARG.split(args):
        key, eq, text = (s.strip() for s in arg.partition("="))
        if not eq or not key.isidentifier() or not text:
            shown = base if base.isprintable() else "ENV_ID"  # the error stays one line
            raise ScnError(f"bad keyword argument {arg!r} in {env_id!r}: write "
                           f"{shown}{SEPARATOR}KEY=VALUE[,KEY=VALUE...]")
        if key in kwargs:
            raise ScnError(f"keyword argument {key!r} given twice in {env_id!r}")
        kwargs[key] = _value(text)
    return base, kwargs


def _text(value: Any) -> str:
    """A value as it is written in a canonical id (read back by ``_value`` as the same)."""
    if isinstance(value, str):
        return value if _value(value) == value and "," not in value else repr(value)
    tight = re.sub(r"\s+", "", repr(value))  # "(-1.0,1.0)": no spaces in directory names
    return tight if _value(tight) == value else repr(value)


def canonical_env_id(env_id: str) -> str:
    """The one spelling of an env id with keyword arguments (keys sorted); plain ids as given."""
    base, kwargs = split_env_id(env_id)
    if not kwargs:
        return base
    return base + SEPARATOR + ",".join(f"{k}={_text(v)}" for k, v in sorted(kwargs.items()))


def base_env_id(env_id: str) -> str:
    """The Gymnasium id without its keyword arguments."""
    return env_id.partition(SEPARATOR)[0]
