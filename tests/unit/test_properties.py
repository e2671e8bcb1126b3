"""Property-based tests (hypothesis) of what validates user input.

* The policy spec parser: every valid spec round-trips through its canonical name, however it
  was spelled (case, surrounding blanks, a bare width); any string either parses or raises
  ``ScnError``, never another exception.
* The config validators (``PPOConfig``, ``ESConfig``, ``RunSpec``): any values of the fields'
  types either build a config whose fields satisfy the ranges checked in ``__post_init__``
  (restated here, in ``*_RANGES``) or raise a one-line ``ScnError`` naming a field, never another
  exception.
* The logs of an interrupted run: after any deletions, truncations, edits, torn rows and garbage
  rows of its CSVs, resume either ends exactly as the uninterrupted run (when a checkpoint's
  logs are still whole) or refuses in one line and changes nothing.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import tempfile
import types
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import event, example, given, settings
from hypothesis import strategies as st

from scn.envs.ids import split_env_id
from scn.errors import ScnError
from scn.fileio import atomic_write
from scn.policies import PolicySpec, parse_spec
from scn.policies.specs import ALGOS, MAX_SIZE, default_depth, normalize_spec
from scn.rundir import EPISODES, LOGS, PROGRESS, read_checkpoint
from scn.trainers import RunSpec, Trainer, register, train
from scn.trainers.base import BACKENDS, Iteration, unregister
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig

FAST = settings(max_examples=150, deadline=None, database=None)

algos = st.sampled_from(ALGOS)
widths = st.one_of(st.integers(1, 64), st.integers(1, MAX_SIZE))


# -- the spec parser -----------------------------------------------------------------------------
@st.composite
def spec_texts(draw) -> str:
    """A spec string of the grammar in ``scn.policies.specs``, in its lower-case spelling."""
    body = draw(st.sampled_from(["mlp", "scn", "linear", "loco"]))
    if body in ("mlp", "scn"):
        body += "-" + "x".join(map(str, draw(st.lists(widths, min_size=1, max_size=4))))
    elif body == "loco" and draw(st.booleans()):
        body += f"-{draw(widths)}"
    return ("cnn-" if draw(st.booleans()) else "") + body


def respell(text: str, draw) -> str:
    """``text`` with random case and surrounding blanks."""
    cased = "".join(c.upper() if draw(st.booleans()) else c for c in text)
    return draw(st.sampled_from(["", " ", "\t"])) + cased + draw(st.sampled_from(["", " ", "\n"]))


@FAST
@given(data=st.data(), text=spec_texts(), algo=algos)
def test_valid_spec_round_trips_through_its_canonical_name(data, text, algo):
    spec = parse_spec(text, algo)
    assert parse_spec(spec.name, algo) == spec
    spelled = respell(text, data.draw)
    assert parse_spec(spelled, algo) == spec
    assert normalize_spec(spelled) == text
    assert all(1 <= w <= MAX_SIZE for w in spec.hidden)


@FAST
@given(data=st.data(), kind=st.sampled_from(["mlp", "scn"]), width=widths, cnn=st.booleans(),
       algo=algos)
def test_bare_width_takes_the_default_depth(data, kind, width, cnn, algo):
    text = ("cnn-" if cnn else "") + f"{kind}-{width}"
    spec = parse_spec(respell(text, data.draw), algo)
    assert spec == PolicySpec(kind, (width,) * default_depth(kind, algo, cnn), cnn=cnn)


SPEC_CHARS = "scnmlpinearox-0123456789 SCNMLPX_."


@FAST
@given(text=st.one_of(st.text(max_size=30), st.text(alphabet=SPEC_CHARS, max_size=20)),
       algo=algos)
def test_any_string_parses_or_raises_scn_error(text, algo):
    try:
        spec = parse_spec(text, algo)
    except ScnError as e:
        assert "\n" not in str(e) and "accepted" in str(e)
        return
    assert all(1 <= w <= MAX_SIZE for w in spec.hidden)
    assert (spec.kind == "loco") == (spec.components > 0) and spec.components <= MAX_SIZE
    assert parse_spec(spec.name, algo) == spec
    assert normalize_spec(text) == text.strip().lower()


@FAST
@given(text=st.text(alphabet="0123456789x", min_size=1, max_size=40), kind=st.sampled_from(
    ["mlp", "scn", "loco"]))
def test_sizes_of_any_length_parse_or_raise_scn_error(text, kind):
    try:
        spec = parse_spec(f"{kind}-{text}", "ppo")
    except ScnError:
        return
    assert all(1 <= w <= MAX_SIZE for w in (*spec.hidden, spec.components) if w)


def test_sizes_over_the_maximum_are_refused():
    with pytest.raises(ScnError, match="at most"):
        parse_spec(f"scn-{MAX_SIZE + 1}", "ppo")
    with pytest.raises(ScnError, match="at most"):
        parse_spec("mlp-" + "9" * 5000, "ppo")  # past Python's int-from-str digit limit
    assert parse_spec(f"scn-{MAX_SIZE}", "es").hidden == (MAX_SIZE,)


# -- the config validators ---------------------------------------------------------------------
def _at_least_one(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


def _finite(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _positive(v) -> bool:
    return _finite(v) and v > 0


def _non_negative(v) -> bool:
    return _finite(v) and v >= 0


def _unit(v) -> bool:
    return _finite(v) and 0 <= v <= 1


PPO_RANGES = {
    **dict.fromkeys(("num_envs", "num_steps", "num_minibatches", "update_epochs"), _at_least_one),
    **dict.fromkeys(("learning_rate", "clip_coef", "max_grad_norm", "adam_eps", "clip_obs",
                     "clip_reward"), _positive),
    **dict.fromkeys(("ent_coef", "vf_coef", "init_out_gain", "init_linear_gain",
                      "obs_min_var"), _non_negative),
    **dict.fromkeys(("gamma", "gae_lambda"), _unit),
    **dict.fromkeys(("linear_inputs", "critic_inputs"),
                    lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0),
    "protocol": lambda v: v in ("baselines-2018", "baselines-2019"),
    **dict.fromkeys(("anneal_lr", "clip_actions", "reset_return"),
                    lambda v: v is None or isinstance(v, bool)),
}
ES_RANGES = {
    "population": lambda v: _at_least_one(v) and v % 2 == 0,
    **dict.fromkeys(("episodes", "num_workers", "final_eval_episodes"), _at_least_one),
    **dict.fromkeys(("sigma", "learning_rate", "obs_clip", "obs_min_var"), _positive),
    **dict.fromkeys(("l2_coef", "action_noise"), _non_negative),
    "obs_norm_prob": _unit,
    "evaluator": lambda v: v in ("serial", "process", "ray"),
}
def _env_id_ok(env_id: str) -> bool:
    try:
        split_env_id(env_id)
    except ScnError:
        return False
    return True


RUN_RANGES = {
    "env_id": _env_id_ok,
    "total_timesteps": lambda v: v >= 1,
    "seed": lambda v: v >= 0,
    "checkpoint_every": lambda v: v >= 1,
    "backend": lambda v: v in BACKENDS,
}


def _values(tp) -> st.SearchStrategy:
    """Values of the annotated type ``tp``, edge cases included."""
    if tp is bool:
        return st.booleans()
    if tp is int:
        return st.one_of(st.integers(-3, 70), st.integers())
    if tp is float:
        return st.one_of(st.floats(-2, 2), st.floats(), st.integers(-3, 3))
    if tp is str:
        return st.text(max_size=20)
    if typing.get_origin(tp) is typing.Literal:
        return st.one_of(st.sampled_from(typing.get_args(tp)), st.text(max_size=10))
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return st.one_of(*(st.none() if a is type(None) else _values(a)
                           for a in typing.get_args(tp)))
    raise AssertionError(f"no strategy for {tp!r}")


def _kwargs(cls: type, required: tuple[str, ...] = ()) -> st.SearchStrategy:
    """Keyword arguments of ``cls``: the required fields always, any of the others."""
    hints = typing.get_type_hints(cls)
    fields = [f.name for f in dataclasses.fields(cls)]
    return st.fixed_dictionaries({n: _values(hints[n]) for n in required},
                                 optional={n: _values(hints[n]) for n in fields
                                           if n not in required})


def _check(cls: type, kwargs: dict, ranges: dict, prefix: str) -> None:
    try:
        cfg = cls(**kwargs)
    except ScnError as e:
        msg = str(e)
        assert "\n" not in msg
        assert any(f"{prefix}{name}" in msg for name in ranges), msg  # names the field
        return
    bad = {n: getattr(cfg, n) for n, ok in ranges.items() if not ok(getattr(cfg, n))}
    assert not bad, f"{cls.__name__} accepted {bad}"
    return cfg


@FAST
@given(kwargs=_kwargs(PPOConfig))
def test_ppo_config_is_valid_or_refused(kwargs):
    cfg = _check(PPOConfig, kwargs, PPO_RANGES, "PPOConfig.")
    if cfg is not None:
        assert cfg.batch_size % cfg.num_minibatches == 0


@FAST
@given(kwargs=_kwargs(ESConfig))
def test_es_config_is_valid_or_refused(kwargs):
    _check(ESConfig, kwargs, ES_RANGES, "ESConfig.")


@FAST
@given(kwargs=_kwargs(RunSpec, required=("env_id", "policy", "seed", "total_timesteps")))
# hypothesis found it: the message repeated the env id's part before "@", a line break in it
@example(kwargs={"env_id": "\n@", "policy": "", "seed": 0, "total_timesteps": 0})
def test_run_spec_is_valid_or_refused(kwargs):
    _check(RunSpec, kwargs, RUN_RANGES, "")


# -- damaged logs of an interrupted run ------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class TallyConfig:
    """A trainer without an env: each iteration draws up to ``episodes`` returns."""

    episodes: int = 3


class TallyLearner:
    """Deterministic from its seed and its state, and fast: the lifecycle is what is tested."""

    def __init__(self, run: RunSpec, cfg: TallyConfig):
        self.rng, self.cfg = np.random.default_rng(run.seed), cfg
        self.total_timesteps = run.total_timesteps

    def done(self, iteration: int, timesteps: int) -> bool:
        return timesteps >= self.total_timesteps

    def start(self) -> None:
        pass

    def iterate(self, iteration: int) -> Iteration:
        returns = 100 * self.rng.normal(size=int(self.rng.integers(0, self.cfg.episodes + 1)))
        episodes = [(10 * (i + 1), float(r), 10) for i, r in enumerate(returns)]
        return Iteration(100, episodes, {"loss": float(self.rng.random())}, {})

    def state_dict(self) -> dict[str, Any]:
        return {"rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = json.loads(state["rng"])

    def save_policy(self, path: Path, metadata: dict[str, Any]) -> None:
        atomic_write(path, json.dumps(self.rng.bit_generator.state).encode())

    def summary_extra(self, iteration: int) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        pass


TALLY = RunSpec("tally-v0", "linear", 5, 2000, checkpoint_every=3)  # 20 iterations
UNTIMED = ("wall_time_s", "steps_per_second")


def untimed_record(run: Path) -> tuple:
    """What resume must reproduce: episodes.csv, progress.csv without its timing columns (the
    last two), the summary without its timings."""
    progress = [ln.rsplit(b",", 2)[0] for ln in (run / PROGRESS).read_bytes().splitlines()]
    summary = json.loads((run / "summary.json").read_text())
    return ((run / EPISODES).read_bytes(), progress,
            {k: v for k, v in summary.items() if k not in UNTIMED})


@pytest.fixture(scope="module")
def tally_runs(tmp_path_factory):
    """An uninterrupted tally run and one stopped after iteration 17 (checkpoints at 9, 12, 15,
    the logs 2 iterations further); the uninterrupted run's record."""
    register(Trainer("tally", TallyConfig, TallyLearner, ("gymnasium",), "es"))
    root = tmp_path_factory.mktemp("tally")
    train(TALLY, TallyConfig(), root / "full")

    def stop(info):
        if info.timesteps >= 1700:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(TALLY, TallyConfig(), root / "cut", progress=stop)
    yield root / "cut", untimed_record(root / "full")
    unregister("tally")


@st.composite
def log_damage(draw) -> list[tuple]:
    """One or two damages: ``(log, kind, where as a fraction of its length, bytes)``, half of
    them near the end, where the rows the checkpoints do not count are."""
    kinds = st.sampled_from(["delete", "truncate", "edit", "torn row", "garbage row"])
    where = st.one_of(st.floats(0, 1), st.floats(0.8, 1))
    return draw(st.lists(st.tuples(st.sampled_from(LOGS), kinds, where,
                                   st.binary(min_size=1, max_size=30)), min_size=1, max_size=2))


def damage(run: Path, log: str, kind: str, where: float, junk: bytes) -> None:
    path = run / log
    if not path.exists():
        return
    data = path.read_bytes()
    at = int(where * len(data))
    end_of_row = data.find(b"\n", at) + 1 or len(data)
    row_start = data.rfind(b"\n", 0, at) + 1
    if kind == "delete":
        path.unlink()
        return
    data = {"truncate": data[:at],
            "edit": data[:at] + junk[:1] + data[at + 1:],
            "torn row": data[:at] + data[end_of_row - 1:],  # the row's end cut off
            "garbage row": data[:row_start] + junk.replace(b"\n", b"") + b"\n" + data[row_start:],
            }[kind]
    path.write_bytes(data)


def tree(path: Path) -> dict[str, bytes]:
    return {p.relative_to(path).as_posix(): p.read_bytes()
            for p in sorted(path.rglob("*")) if p.is_file()}


def some_checkpoint_is_whole(cut: Path, damaged: Path) -> bool:
    """Whether the damaged logs still begin with what one of the checkpoints counts."""
    for ckpt in (cut / "checkpoints").glob("*.ckpt"):
        sizes = read_checkpoint(ckpt)["logs"]
        now = {n: (damaged / n).read_bytes() if (damaged / n).exists() else None for n in LOGS}
        if all(now[n] is not None and now[n][:s] == (cut / n).read_bytes()[:s]
               for n, s in sizes.items()):
            return True
    return False


@settings(max_examples=80, deadline=None, database=None)
@given(damages=log_damage())
def test_damaged_logs_resume_exactly_or_are_refused(tally_runs, damages):
    cut, reference = tally_runs
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        shutil.copytree(cut, run)
        for d in damages:
            damage(run, *d)
        before, whole = tree(run), some_checkpoint_is_whole(cut, run)
        try:
            train(TALLY, TallyConfig(), run, resume=True)
        except ScnError as e:
            event("refused")
            assert not whole, f"refused although a checkpoint's logs are whole: {e}"
            assert "\n" not in str(e) and str(e).startswith(f"cannot resume {run}")
            assert tree(run) == before and not list(Path(tmp).glob("*.lock"))
        else:
            event("resumed exactly")
            assert whole, "resumed although no checkpoint's logs are whole"
            assert untimed_record(run) == reference
