import pytest

from scn.errors import ScnError
from scn.policies import PolicySpec, parse_spec


@pytest.mark.parametrize(
    ("text", "algo", "expected"),
    [
        ("scn-16", "ppo", PolicySpec("scn", (16, 16))),
        ("scn-16", "acktr", PolicySpec("scn", (16, 16))),
        ("scn-16", "es", PolicySpec("scn", (16,))),
        ("mlp-64", "ppo", PolicySpec("mlp", (64, 64))),
        ("mlp-64", "es", PolicySpec("mlp", (64, 64))),
        ("mlp-16", "es", PolicySpec("mlp", (16, 16))),
        ("scn-32x32", "es", PolicySpec("scn", (32, 32))),
        ("mlp-8x4x2", "ppo", PolicySpec("mlp", (8, 4, 2))),
        ("linear", "ppo", PolicySpec("linear")),
        ("loco-16", "es", PolicySpec("loco", components=16)),
        ("loco", "es", PolicySpec("loco", components=16)),
        ("loco-4", "es", PolicySpec("loco", components=4)),
        ("cnn-scn-8", "ppo", PolicySpec("scn", (8,), cnn=True)),
        ("cnn-mlp-512", "ppo", PolicySpec("mlp", (512,), cnn=True)),
        ("SCN-16", "ppo", PolicySpec("scn", (16, 16))),
        # a depth after the kind: D layers of W, in every family
        ("mlp1-16", "es", PolicySpec("mlp", (16,))),
        ("mlp1-16", "ppo", PolicySpec("mlp", (16,))),
        ("scn2-16", "es", PolicySpec("scn", (16, 16))),
        ("scn1-16", "ppo", PolicySpec("scn", (16,))),
        ("mlp3-8", "ppo", PolicySpec("mlp", (8, 8, 8))),
    ],
)
def test_parse(text, algo, expected):
    assert parse_spec(text, algo) == expected


@pytest.mark.parametrize("text", ["scn-16", "mlp-64", "linear", "loco-16", "cnn-scn-8", "scn-4x8",
                                  "mlp1-16", "scn1-16", "cnn-mlp-512"])
@pytest.mark.parametrize("algo", ["es", "ppo"])
def test_canonical_name_round_trips_in_every_family(text, algo):
    """A policy file records ``spec.name``: it must mean the same network whichever family
    reads it (ES's one-layer ``scn-16`` is written ``scn1-16``)."""
    spec = parse_spec(text, algo)
    for family in ("es", "ppo", "acktr"):
        assert parse_spec(spec.name, family) == spec


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("scn-", "needs a size"),
        ("scn-0", "positive integers"),
        ("mlp--3", "positive integers"),
        ("mlp-16x", "positive integers"),
        ("mlp-x16", "positive integers"),
        ("scn-016", "positive integers"),
        ("foo", "unknown policy spec"),
        ("", "unknown policy spec"),
        ("loco-4x4", "one size"),
        ("cnn-", "unknown policy spec"),
        ("mlp1-16x16", "not both"),
        ("loco2-16", "for mlp and scn"),
        ("mlp0-16", "unknown policy spec"),
        ("mlp1234-16", "at most 999 layers"),
    ],
)
def test_bad_specs_name_problem_and_accepted(text, fragment):
    with pytest.raises(ScnError) as err:
        parse_spec(text, "ppo")
    msg = str(err.value)
    assert fragment in msg
    assert "accepted" in msg and "\n" not in msg


def test_unknown_algo():
    with pytest.raises(ScnError, match="unknown algo"):
        parse_spec("scn-16", "sac")
