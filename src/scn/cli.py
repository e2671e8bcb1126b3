"""The ``scn`` command line: tyro subcommands over frozen dataclasses.

Every user-facing error is one line on stderr, ``scn: error: ...``, and exit code 2, with no
traceback: a ``ScnError``, and also an ``OSError`` (a full disk, a read-only or missing path:
the line names the file and what to do) or an undecodable file that reaches ``main``. Parse
errors (an unknown flag, a value of the wrong type, an invalid choice) are tyro's own usage
report, also with exit code 2. Ctrl-C exits with 130; a closed stdout (``scn --help | head -1``)
ends the command quietly, as a SIGPIPE would. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, make_dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from scn.errors import ScnError


@dataclass(frozen=True)
class ParamsCmd:
    """Print a policy's exact parameter count; several --policy values print a comparison table.

    Percentages compare network parameters (the Gaussian log-std vector is counted separately)
    with those of MLP-64 (the paper's baseline: SCN-16 as a % of MLP-64) when it is listed, else
    with the first policy listed; the column header says which.
    """

    policy: tuple[str, ...]
    """One or more policy specs, e.g. --policy scn-16 mlp-64."""
    algo: Literal["es", "ppo", "acktr"] = "ppo"
    """Trainer family: decides the default depth and the head (ES: deterministic, no log-std)."""
    env: str | None = None
    """Env id whose spaces to use, e.g. HalfCheetah-v5."""
    obs_dim: tuple[int, ...] | None = None
    """Observation shape without an env: N, or C H W for image frames (e.g. 4 84 84)."""
    act_dim: int | None = None
    """Action dimension without an env (number of actions with --discrete)."""
    discrete: bool = False
    """With --act-dim: a discrete action space of that many actions."""
    json: bool = False
    """Print JSON instead of a table."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.policies import ActionSpace, count_params, count_value_head, make_policy

        if not self.policy:
            raise ScnError("give at least one policy spec: --policy scn-16 [mlp-64 ...]")
        if self.env is not None:
            if self.obs_dim is not None or self.act_dim is not None:
                raise ScnError("give either --env or --obs-dim/--act-dim, not both")
            from scn.envs import env_spaces

            obs_space, act_space = env_spaces(self.env)
        elif self.obs_dim is not None and self.act_dim is not None:
            if self.act_dim < 1 or min(self.obs_dim) < 1:
                raise ScnError("--obs-dim and --act-dim must be positive")
            obs_space = tuple(self.obs_dim)
            act_space = ActionSpace("discrete", self.act_dim) if self.discrete else \
                ActionSpace.box(self.act_dim)
        else:
            raise ScnError("give --env ENV_ID, or both --obs-dim N and --act-dim N")
        if self.algo == "acktr":  # its continuous variant reads [obs, previous obs]
            from scn.trainers.acktr import policy_obs_shape

            kind = act_space.kind if isinstance(act_space, ActionSpace) else \
                ActionSpace.from_gym(act_space).kind
            shape = tuple(getattr(obs_space, "shape", obs_space) or ())
            wide = policy_obs_shape(shape, kind)
            if wide != shape:
                obs_space = wide
        rows, specs = [], []
        for text in self.policy:
            policy = make_policy(text, self.algo, obs_space, act_space)
            n = count_params(policy)
            specs.append(policy.spec)
            rows.append({"policy": text, "spec": policy.spec.name, "head": policy.head,
                         "params": n.network, "log_std": n.log_std, "total": n.total})
            critic = count_value_head(policy)
            if critic is not None:  # CNN specs: the value head on the policy's own trunk
                rows[-1]["critic_head"] = critic
        base = baseline_row(specs, self.algo)
        ref = rows[0 if base is None else base]
        for row in rows:
            row["percent"] = round(100.0 * row["params"] / ref["params"], 2)
            row["percent_of"] = ref["policy"]
        if self.json:
            print(json.dumps(rows, indent=2))
            return
        print_params_table(rows, self.algo,
                           ref["policy"] + (" (first listed)" if base is None else ""))


def baseline_row(specs: Sequence[Any], algo: str) -> int | None:
    """Index of the first MLP-64 of the trainer family (``mlp-64`` at its default depth), the
    baseline the paper compares SCN-16 with, or on a CNN trunk the first MLP-512 (Baselines'
    Atari ``CnnPolicy``, the paper's Table 3 baseline); None when none is listed."""
    from scn.policies.specs import default_depth

    for i, spec in enumerate(specs):
        width = 512 if spec.cnn else 64
        if spec.kind == "mlp" and spec.hidden == (width,) * default_depth("mlp", algo, spec.cnn):
            return i
    return None


def print_params_table(rows: list[dict], algo: str, of: str) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"parameters ({algo})")
    for col in ("policy", "spec", "params", "log-std", "total", f"% of {of}"):
        table.add_column(col, justify="left" if col in ("policy", "spec") else "right")
    critic = any("critic_head" in r for r in rows)
    if critic:
        table.add_column("critic head", justify="right")
    for r in rows:
        table.add_row(r["policy"], r["spec"], str(r["params"]), str(r["log_std"]),
                      str(r["total"]), f"{r['percent']:.1f}",
                      *([str(r.get("critic_head", ""))] if critic else []))
    Console(width=110).print(table)
    if critic:
        print("critic head: the value head's parameters on the policy's own conv trunk (PPO); "
              "cnn-mlp-512's value reads its fc 512, the others get an fc 512 of their own")


@dataclass(frozen=True)
class DemoCmd:
    """The main job: PPO trains SCN-16 and MLP-64 on HalfCheetah-v5 (500k steps each) and prints
    a comparison table and the learning curves.
    """

    env: str = "HalfCheetah-v5"
    """Env id."""
    total_timesteps: int = 500_000
    """Budget per policy."""
    seed: int = 1
    """Seed."""
    out: str = "runs/demo"
    """Root of the run directories (finished runs are reused, partial ones resumed)."""
    progress: bool = True
    """Show a progress bar."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.demo import DemoConfig, run_demo

        if self.seed < 0:
            raise ScnError("--seed must be non-negative")
        if self.total_timesteps < 1:
            raise ScnError(f"--total-timesteps must be positive, got {self.total_timesteps}")
        cfg = DemoConfig(self.env, total_timesteps=self.total_timesteps, seed=self.seed,
                         out=self.out)
        with os_errors_in(f"the demo's runs directory {self.out}"), \
                progress_bar(self.progress) as report:
            run_demo(cfg, report)


@dataclass(frozen=True)
class TrainOptions:
    """Train a policy and write a run directory (config, CSV and TensorBoard logs, checkpoints,
    policy.scn, summary.json). An existing directory is continued with --resume, never overwritten.

    Settings: the trainer's defaults for the env (PPO on an Atari game: Baselines' Atari
    settings, ATARI_PPO, whatever the defaults below say), with each --ALGO.FIELD flag given on
    top.
    """

    env: str
    """Env id, e.g. HalfCheetah-v5; Gymnasium keyword arguments after @: Ant-v5@KEY=VALUE,...."""
    policy: str = "scn-16"
    """Policy spec: scn-16, mlp-64, mlp-16, linear, loco-16, scn-32x32, ..."""
    seed: int = 1
    """Seed of every random stream (the paper uses seeds 1..5)."""
    seeds: tuple[int, ...] = ()
    """Several seeds of this run instead of --seed, trained together (backend jax: one XLA
    program per iteration, vmap over the seeds; otherwise one after another), each into its own
    run directory: --out must then contain {seed}."""
    total_timesteps: int = 2_000_000
    """Training budget in env steps (the paper: 2M)."""
    out: str | None = None
    """Run directory; default runs/ENV/ALGO/POLICY/seed-N."""
    resume: bool = False
    """Continue the run in --out from its last checkpoint."""
    backend: Literal["gymnasium", "envpool", "jax"] = "gymnasium"
    """Env backend: gymnasium; envpool (faster C++ envs; resumed runs restart their episodes);
    jax (JAX-native envs such as scn/Merge-v1, stepped inside XLA by every trainer)."""
    checkpoint_every: int = 10
    """Checkpoint every N iterations / ES generations (and at the end)."""
    progress: bool = True
    """Show a progress bar."""
    capture_video: int = 0
    """Every N iterations (and at the end), a 10 s video of the deterministic policy into
    RUN_DIR/videos/ (MuJoCo, PyBullet, driving, Atari); 0: none. Training is the same with it."""

    def out_dir(self, seed: int | None = None) -> Path:
        seed = self.seed if seed is None else seed
        if self.out is not None:
            return Path(self.out.replace("{seed}", str(seed)))
        from scn.policies.specs import normalize_spec
        from scn.rundir import run_path

        return Path("runs") / run_path(self.env, self.algo, normalize_spec(self.policy), seed)

    def run(self, given: Mapping[str, frozenset[str]]) -> None:
        from scn.policies.specs import normalize_spec
        from scn.trainers import RunSpec, get_trainer, train_seeds

        get_trainer(self.algo)
        refuse_other_trainers(given, (self.algo,), f"--algo {self.algo}")
        seeds = list(self.seeds) or [self.seed]
        if len(set(seeds)) != len(seeds):
            raise ScnError(f"--seeds must be distinct, got {' '.join(map(str, seeds))}")
        if len(seeds) > 1 and self.out is not None and "{seed}" not in self.out:
            raise ScnError("--out must contain {seed} when --seeds trains several seeds (each "
                           "into its own run directory), e.g. --out runs/x/seed-{seed}")
        specs = [RunSpec(self.env, normalize_spec(self.policy), seed, self.total_timesteps,
                         self.backend, self.checkpoint_every) for seed in seeds]
        config = run_config(self.algo, self.env, getattr(self, self.algo), given)
        outs = [self.out_dir(seed) for seed in seeds]
        existed = [out.exists() for out in outs]
        snapshot = video_capture(self.env, self.capture_video)
        try:
            with progress_bar(self.progress) as report:
                summaries = train_seeds(specs, config, [str(o) for o in outs], self.resume,
                                        report, snapshot)
        except BrokenPipeError:
            raise
        except OSError as e:
            hit = next((o for o in outs if e.filename and str(o) in str(e.filename)), outs[0])
            raise ScnError(train_os_error(e, hit, existed[outs.index(hit)])) from e
        for out, s in zip(outs, summaries, strict=True):
            print(f"{out}: {s.timesteps} steps, {s.episodes} episodes, final reward "
                  f"{s.final_reward:.1f}, average episodic reward "
                  f"{s.average_episodic_reward:.1f}, {s.steps_per_second:.0f} steps/s")


def run_config(algo: str, env_id: str, parsed: Any, given: Mapping[str, frozenset[str]]) -> Any:
    """``scn train``'s config: what a run of ``algo`` on ``env_id`` starts from (``base_config``:
    the class defaults, or the env family's, PPO's Atari settings on a game) with the
    ``--ALGO.FIELD`` flags given on the command line on top. ``parsed`` holds every field at its
    class default but for those flags; a sweep's command lines rely on this (``Cell.train_args``
    writes the differences from the same start)."""
    import dataclasses

    from scn.trainers.base import base_config

    return dataclasses.replace(base_config(algo, env_id),
                               **{f: getattr(parsed, f) for f in given.get(algo, ())})


def video_capture(env_id: str, every: int) -> Any:
    """``--capture-video N``'s snapshot hook (None for 0), refused now if the env cannot be
    filmed."""
    if every == 0:
        return None
    from scn.render.capture import VideoCapture

    return VideoCapture(env_id, every)


def os_error_parts(e: OSError) -> tuple[str, str]:
    """``(what happened, naming the file when the error does; what to do)`` for an OSError."""
    where = " -> ".join(str(f) for f in (e.filename, e.filename2) if f is not None)
    what = e.strerror or str(e) or type(e).__name__
    what = f"{where}: {what}" if where else f"{what} ({errno.errorcode.get(e.errno, 'OSError')})"
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        advice = "free some disk space"
    elif e.errno in (errno.EACCES, errno.EPERM):
        advice = "choose a location you can write to (--out) or fix its permissions"
    elif e.errno == errno.EROFS:
        advice = "the file system is read-only: choose another location (--out)"
    elif e.errno in (errno.ENOTDIR, errno.EEXIST):
        advice = "a file is in the way where a directory must be: choose another path"
    elif e.errno == errno.EISDIR:
        advice = "that is a directory: give a file path"
    elif e.errno == errno.ENOENT:
        advice = "check the path"
    elif e.errno in (errno.EMFILE, errno.ENFILE):
        advice = "too many open files: raise the limit (ulimit -n) or run fewer workers"
    else:
        advice = "check the path, the free space and the permissions"
    return what, advice


def os_error_line(e: OSError) -> str:
    what, advice = os_error_parts(e)
    return f"{what}; {advice}, then rerun"


@contextlib.contextmanager
def os_errors_in(where: str):
    """An OSError that names no file (a write on a full disk) gets ``where`` in front, so that its
    one line says what was being written; one that names its file goes on to ``main`` as is."""
    try:
        yield
    except BrokenPipeError:
        raise
    except OSError as e:
        if e.filename is not None:
            raise
        raise ScnError(f"{where}: {os_error_line(e)}") from e


def train_os_error(e: OSError, out: Path, existed: bool) -> str:
    """The message for an OSError while training into ``out``: what the directory still holds."""
    from scn.rundir import CONFIG

    what, advice = os_error_parts(e)
    if (out / CONFIG).is_file():
        return (f"training into {out} stopped: {what}; {out} keeps everything up to its last "
                f"checkpoint: {advice}, then continue it with the same command and --resume")
    if out.exists() and not existed:
        return (f"cannot create the run directory {out}: {what}; {advice}, remove the partly "
                f"created {out} and rerun")
    return f"cannot create the run directory {out}: {what}; {advice}, then rerun"


def default_references(name: str) -> list[Path]:
    """A set's committed archives: ``results/NAME``, then its variants ``results/NAME-*`` (e.g.
    ``results/scn-vs-mlp-ppo2018``, the set's PPO under the other protocol)."""
    results = Path("results")
    return [results / name, *sorted(p for p in results.glob(f"{name}-*") if p.is_dir())]


def check_budgets(cells: Sequence[Any]) -> None:
    """Refuse, before a sweep writes anything, a run whose budget is less than one batch of its
    trainer (a config with a ``batch_size``, such as PPO's, runs whole batches)."""
    for c in cells:
        batch = getattr(c.config, "batch_size", None)
        if isinstance(batch, int) and c.total_timesteps < batch:
            raise ScnError(f"{c.run_dir}: the budget ({c.total_timesteps} env steps) is less "
                           f"than one {c.algo} iteration ({batch} env steps): raise --budget or "
                           f"lower --{c.algo}.num-steps")


# -- the trainer registry in the command line --------------------------------------------------
def trainer_fields(what: str) -> list[tuple[str, Any, Any]]:
    """One ``--NAME.*`` group per registered trainer: its config dataclass, defaults as given."""
    from scn.trainers import trainers

    return [(t.name, Annotated[t.config, tyro.conf.arg(help=f"{t.name} {what}: {t.description}")],
             field(default_factory=t.config)) for t in trainers().values()]


def algo_field(default: str = "ppo") -> tuple[str, Any, Any]:
    """``--algo``: a string checked against the registry in ``run`` (one-line error), not a
    parser choice."""
    from scn.trainers import trainers

    names = ", ".join(trainers())
    return ("algo", Annotated[str, tyro.conf.arg(help=f"Trainer: {names}.")],
            field(default=default))


def given_config_flags(argv: Sequence[str]) -> dict[str, frozenset[str]]:
    """The config fields set explicitly on the command line, per trainer: ``--ppo.ent-coef 0``
    and ``--ppo.no-anneal-lr`` give ``{"ppo": {"ent_coef", "anneal_lr"}}``.

    Experiment sets and sweeps apply exactly these on top of their own settings, so a flag wins
    even when its value equals the class default.
    """
    from scn.trainers import trainers

    out: dict[str, set[str]] = {}
    for t in trainers().values():
        names = {f.name for f in fields(t.config)}
        for arg in argv:
            if not arg.startswith(f"--{t.name}."):
                continue
            key = arg[len(t.name) + 3:].split("=", 1)[0].replace("-", "_")
            if key not in names and key.startswith("no_") and key[3:] in names:
                key = key[3:]
            if key in names:
                out.setdefault(t.name, set()).add(key)
    return {k: frozenset(v) for k, v in out.items()}


def refuse_other_trainers(given: Mapping[str, frozenset[str]], algos: Sequence[str],
                          what: str) -> None:
    """A ``--NAME.*`` flag for a trainer that will not run is a mistake, not a no-op."""
    unused = [a for a in given if a not in algos]
    if unused:
        flags = ", ".join(f"--{a}.{f.replace('_', '-')}" for a in unused for f in sorted(given[a]))
        raise ScnError(f"{flags} set {' and '.join(unused)} settings, but {what} trains with "
                       f"{', '.join(algos)} only")


def explicit_overrides(cmd: Any, given: Mapping[str, frozenset[str]]) -> dict[str, dict]:
    """``{algo: {field: value}}`` for the config flags given on the command line."""
    return {algo: {f: getattr(getattr(cmd, algo), f) for f in sorted(names)}
            for algo, names in given.items()}


class progress_bar:  # noqa: N801 (used as a context manager)
    """Progress fed by the trainers' per-iteration callback: a rich bar when stderr is a
    terminal; otherwise (a log file, a pipe) one line on stderr after the first iteration, then
    at least every ``LOG_EVERY_S`` seconds or ``LOG_EVERY_FRACTION`` of the budget, and at the
    end; nothing when disabled (``--no-progress``)."""

    LOG_EVERY_S = 30.0
    LOG_EVERY_FRACTION = 0.1

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()
        self.log = enabled and not self.enabled

    def __enter__(self):
        if self.log:
            self.logged_at, self.logged_steps = -1.0, -1
            return self.log_line
        if not self.enabled:
            return None
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn("{task.completed:>9,.0f}/{task.total:,.0f} steps"),
                            BarColumn(), TextColumn("{task.fields[sps]:>6.0f} steps/s"),
                            TextColumn("return {task.fields[ret]}"), TimeRemainingColumn())
        self.bar.start()
        self.task = None
        return self.report

    def report(self, info) -> None:
        """``info``: a ``scn.trainers.ProgressInfo``."""
        ret = "       -" if info.recent_return is None else f"{info.recent_return:8.1f}"
        if self.task is None:
            self.task = self.bar.add_task("train", total=info.total, sps=0.0, ret=ret)
        self.bar.update(self.task, completed=info.timesteps, sps=info.sps, ret=ret)

    def log_line(self, info) -> None:
        """``info``: a ``scn.trainers.ProgressInfo``; one line when one is due."""
        now = time.monotonic()
        if info.timesteps < self.logged_steps:  # the next run of a demo
            self.logged_steps = -1
        due = (self.logged_steps < 0 or info.timesteps >= info.total
               or now - self.logged_at >= self.LOG_EVERY_S
               or info.timesteps - self.logged_steps >= self.LOG_EVERY_FRACTION * info.total)
        if not due:
            return
        self.logged_at, self.logged_steps = now, info.timesteps
        ret = "-" if info.recent_return is None else f"{info.recent_return:.1f}"
        pct = 100.0 * info.timesteps / info.total if info.total else 100.0
        print(f"scn: progress: {info.timesteps:,}/{info.total:,} steps ({pct:.0f}%), "
              f"{info.sps:,.0f} steps/s, recent return {ret}", file=sys.stderr, flush=True)

    def __exit__(self, *exc):
        if self.enabled:
            self.bar.stop()
        return False


@dataclass(frozen=True)
class EvalCmd:
    """Run a trained policy deterministically (the Gaussian mean), or sampling its action
    distribution (--stochastic), optionally with test-time Gaussian noise on actions or
    observations, or with one SCN stream alone (SCN-L / SCN-N).
    """

    run_dir: tyro.conf.Positional[str]
    """A finished run directory."""
    episodes: int = 10
    """Evaluation episodes (reset seeds seed, seed+1, ...)."""
    action_noise: float = 0.0
    """Std of Gaussian noise added to each action (before clipping to the bounds)."""
    obs_noise: float = 0.0
    """Std of Gaussian noise added to each raw observation."""
    module: Literal["full", "linear", "nonlinear"] = "full"
    """SCN stream(s) to run: full, linear (SCN-L) or nonlinear (SCN-N)."""
    seed: int = 0
    """Seed of the evaluation episodes and the noise."""
    stochastic: bool = False
    """Sample each action from the policy's distribution (PPO / ACKTR: the Gaussian with its
    learned std, as in training) instead of taking its mean; ES policies are refused."""
    json: bool = False
    """Print JSON."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        import math

        from scn.evaluate import evaluate, load_run

        if self.seed < 0:
            raise ScnError("--seed must be non-negative")
        if self.episodes < 1:
            raise ScnError(f"--episodes must be at least 1, got {self.episodes}")
        for flag, std in (("--action-noise", self.action_noise), ("--obs-noise", self.obs_noise)):
            if not math.isfinite(std) or std < 0:
                raise ScnError(f"{flag} is a noise std: it must be finite and non-negative, "
                               f"got {std}")
        policy, config = load_run(self.run_dir)
        res = evaluate(policy, config["env_id"], self.episodes, self.action_noise, self.obs_noise,
                       self.module, self.seed, stochastic=self.stochastic)
        out = {"run_dir": self.run_dir, "env_id": config["env_id"], "policy": config["policy"],
               "module": self.module, "stochastic": self.stochastic,
               "action_noise": self.action_noise,
               "obs_noise": self.obs_noise, "episodes": self.episodes, "mean_return": res.mean,
               "std_return": res.std, "returns": res.returns, **environment_json(config)}
        if self.json:
            print(json.dumps(out, indent=2))
        else:
            mode = "sampled actions, " if self.stochastic else ""
            print(f"{config['env_id']} {config['policy']} ({self.module}): return "
                  f"{res.mean:.1f} +- {res.std:.1f} over {self.episodes} episodes "
                  f"({mode}action noise {self.action_noise}, obs noise {self.obs_noise})")
            print("\n".join(environment_lines(config)))


def environment_json(config: dict) -> dict:
    """``scn eval --json``'s record of where the run was trained and what differs now."""
    from scn import provenance

    return {"trained_in": config.get(provenance.KEY),
            "environment_now": provenance.environment(),
            "environment_differs": provenance.environment_diff(config.get(provenance.KEY),
                                                               provenance.environment())}


def environment_lines(config: dict) -> list[str]:
    """Where the run was trained (``config.json``'s environment) and what differs here."""
    from scn import provenance

    doc = environment_json(config)
    lines = [f"trained in: {provenance.describe(doc['trained_in'])}"]
    if doc["environment_differs"]:
        lines.append("evaluated in another environment: " + ", ".join(doc["environment_differs"]))
    return lines


@dataclass(frozen=True)
class VerifyCmd:
    """Replay the first iterations of a run (finished, or archived by scn archive) from its
    config and seed in a temporary directory, and compare the replay's logs (and its state,
    where the run kept a checkpoint there) with the recorded ones. Prints where they first
    differ and the recorded environment entries (library versions, CPU) that differ from this
    one. Nothing is written into RUN_DIR. Exit code 0: identical; 1: they differ; 2: bad input.
    """

    run_dir: tyro.conf.Positional[str]
    """A run directory."""
    iterations: int = 3
    """Iterations (PPO / ACKTR updates, ES generations) to replay, from the first."""
    all: bool = False
    """Replay the whole run (then policy.scn and summary.json are compared too)."""
    json: bool = False
    """Print JSON."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from dataclasses import asdict

        from scn.verify import report_lines, verify

        result = verify(self.run_dir, self.iterations, self.all)
        if self.json:
            print(json.dumps({**asdict(result), "identical": result.identical}, indent=2))
        else:
            print("\n".join(report_lines(result)))
        if not result.identical:
            _flush_stdout()
            sys.exit(1)


# -- sweeps and experiment sets (scn.experiments.sweep / sets) ---------------------------------
_KEY_AHEAD = re.compile(r"\s*[A-Za-z_]\w*\s*=")


def _split_item(item: str) -> list[str]:
    """Split at commas outside brackets and not before ``KEY=`` (those are an env id's)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(item):
        depth += (ch in "([{") - (ch in ")]}")
        if ch == "," and depth == 0 and not _KEY_AHEAD.match(item, i + 1):
            parts.append(item[start:i])
            start = i + 1
    return [*parts, item[start:]]


def _split_list(values: tuple[str, ...] | None) -> list[str] | None:
    """``--seeds 1,2 3`` -> ["1", "2", "3"]: values may be given comma- or space-separated; the
    commas of an env id's keyword arguments stay in it (``Ant-v5@a=1,b=(0,1)``)."""
    if values is None:
        return None
    return [v.strip() for item in values for v in _split_item(item) if v.strip()]


def _int_list(values: tuple[str, ...] | None, flag: str) -> tuple[int, ...] | None:
    items = _split_list(values)
    if items is None:
        return None
    try:
        return tuple(int(v) for v in items)
    except ValueError as e:
        raise ScnError(f"{flag} takes integers (comma- or space-separated), got "
                       f"{' '.join(values or ())!r}") from e


def _str_list(values: tuple[str, ...] | None) -> tuple[str, ...] | None:
    items = _split_list(values)
    return None if items is None else tuple(items)


def _report_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("scn.experiments.report") is not None


def print_plan(sweep, out: str, as_json: bool, archive: str | None = None) -> None:
    """``--dry-run``: every planned run with its full trainer config and what the sweep would do
    with it given OUT and the archive (start, resume, skip, busy, refuse), then the evaluations
    (write, after training, skip, blocked) and the counts. Reads, never writes."""
    from scn.trainers.base import config_record

    runs, evals = preview(sweep, out, archive)
    if as_json:
        print(json.dumps({"experiment": sweep.name, "out": out, "archive": archive,
                          "runs": [{**c.to_json(), "action": p.action, "detail": p.detail}
                                   for c, p in zip(sweep.cells, runs, strict=True)],
                          "evaluations": [{**e.to_json(), "action": p.action, "detail": p.detail}
                                          for e, p in zip(sweep.evaluations, evals, strict=True)]},
                         indent=2))
        return
    print(f"{sweep.name}: {len(sweep.cells)} runs, {len(sweep.evaluations)} evaluations -> {out} "
          "(dry run: nothing is trained or written)")
    for c, p in zip(sweep.cells, runs, strict=True):
        settings = " ".join(f"{k}={v}" for k, v in config_record(c.config).items())
        print(f"{p.action:<8} {c.run_dir}" + (f"  ({p.detail})" if p.detail else ""))
        print(f"    {c.algo} {c.env_id} {c.policy} seed {c.seed}, {c.total_timesteps} steps, "
              f"backend {c.backend}, checkpoint every {c.checkpoint_every}\n"
              f"    {c.algo}: {settings}")
    for e, p in zip(sweep.evaluations, evals, strict=True):
        sources = ", ".join(c.run_dir for c in e.sources)
        print(f"eval {p.action:<14} {e.output}: {e.kind} of {sources}"
              + (f"  ({p.detail})" if p.detail else ""))
    print(plan_counts(runs, evals))


def preview(sweep, out: str, archive: str | None):
    """What the sweep would do with each run and evaluation (``preview_sweep``), read-only."""
    from scn.experiments.sweep import preview_sweep

    with os_errors_in(f"the runs directory {out}"):
        return preview_sweep(sweep, Path(out).absolute(),
                             None if archive is None else Path(archive).absolute())


def plan_counts(runs, evals) -> str:
    """How many runs and evaluations each action gets (a dry run's last line, a sweep's
    second)."""
    run, ev = Counter(p.action for p in runs), Counter(p.action for p in evals)
    archived = sum(p.action == "skip" and p.detail.startswith("in the archive") for p in runs)
    line = (f"plan: {run['start'] + run['resume']} of {len(runs)} runs to train "
            f"({run['start']} to start, {run['resume']} to resume), {run['skip']} to skip "
            f"({archived} in the archive), {run['busy']} busy, {run['refuse']} refused")
    if evals:
        line += (f"; evaluations: {ev['write']} to write now, {ev['after training']} after "
                 f"training, {ev['skip']} to skip, {ev['blocked']} blocked")
    return line


def check_archive(archive: str | None) -> None:
    """``--archive`` must name an existing results archive (``scn archive`` writes one)."""
    if archive is not None and not Path(archive).is_dir():
        raise ScnError(f"--archive {archive} is not a directory: give a results archive written "
                       "by scn archive RUNS_DIR DEST")


def _run_sweep(sweep, out: str, executor: str, workers: int | None, ray_address: str | None,
               ray_files: str | None = None, ray_runtime_env: str | None = None,
               archive: str | None = None):
    from scn.experiments.sweep import make_executor, run_sweep

    counts = plan_counts(*preview(sweep, out, archive))
    ex = make_executor(executor, workers, ray_address, ray_files, ray_runtime_env)
    print(f"{sweep.name}: {len(sweep.cells)} runs, {len(sweep.evaluations)} evaluations -> "
          f"{out} ({executor} executor, {ex.slots} at a time)"
          + (f"; cells in the archive {archive} are skipped" if archive else ""))
    print(counts, flush=True)
    with os_errors_in(f"the runs directory {out}"):
        return run_sweep(sweep, out, ex, archive=archive)


@dataclass(frozen=True)
class SweepOptions:
    """Train a custom grid (algos x envs x policies x seeds) into one runs directory.

    Finished runs are skipped, partial ones resumed, missing ones started; rerun the same command
    after an interruption. Lists take comma- or space-separated values. Each run starts from the
    settings scn train starts from on its env (PPO on an Atari game: Baselines' Atari settings);
    --NAME.FIELD flags set that trainer's settings for every run of it.
    """

    envs: tuple[str, ...]
    """Env ids, e.g. --envs HalfCheetah-v5 Hopper-v5 (Gymnasium keyword arguments: Ant-v5@K=V)."""
    policies: tuple[str, ...] = ("scn-16", "mlp-64")
    """Policy specs."""
    algos: tuple[str, ...] = ("ppo",)
    """Trainers (scn train --help lists them)."""
    seeds: tuple[str, ...] = ("1", "2", "3", "4", "5")
    """Seeds (the paper: 1..5)."""
    budget: int = 2_000_000
    """Env steps per run (the paper: 2M)."""
    backend: Literal["gymnasium", "envpool", "jax"] = "gymnasium"
    """Env backend of every run (jax: JAX-native envs inside XLA)."""
    out: str = "runs/sweep"
    """Runs directory (holds sweep.json, the run directories, their logs)."""
    name: str = "sweep"
    """Experiment name recorded in sweep.json."""
    executor: Literal["local", "ray", "inline"] = "local"
    """local: worker processes on this machine; ray: Ray tasks (a local Ray or a cluster);
    inline: one run at a time in this process (debugging)."""
    workers: int | None = None
    """Runs trained at once (default: local, the CPU count; ray, the cluster's CPUs)."""
    ray_address: str | None = None
    """With --executor ray: 'auto' or HOST:PORT joins a cluster; None starts a local Ray."""
    ray_files: Literal["auto", "ship", "shared"] | None = None
    """With --executor ray: shared: nodes see --out; ship: runs train on each node's disk and
    come back through Ray; auto (default): each node checks."""
    ray_runtime_env: str | None = None
    """With --executor ray: a Ray runtime_env as JSON for every run, how nodes get scn's extras,
    e.g. '{"pip": ["scn[mujoco]"]}'."""
    checkpoint_every: int = 10
    """Checkpoint every N iterations / generations."""
    archive: str | None = None
    """A results archive (scn archive): skip the cells it holds finished with these settings."""
    dry_run: bool = False
    """Print the planned runs, their full configs and what the sweep would do with each (start,
    resume, skip: finished or in --archive, busy, refuse), then the evaluations; write nothing."""
    json: bool = False
    """With --dry-run: print the plan as JSON."""

    def run(self, given: Mapping[str, frozenset[str]]) -> None:
        from scn.experiments.sets import check_envs, check_grid_options, grid
        from scn.experiments.sweep import Sweep
        from scn.policies.specs import normalize_spec

        seeds = _int_list(self.seeds, "--seeds") or ()
        envs, algos = _str_list(self.envs) or (), _str_list(self.algos) or ()
        check_grid_options(self.budget, seeds, envs, algos, self.name)
        policies = tuple(dict.fromkeys(normalize_spec(p) for p in _str_list(self.policies) or ()))
        # no set's settings: each run starts where scn train starts on its env
        cells = grid(algos, envs, policies, seeds, self.budget,
                     explicit_overrides(self, given), self.checkpoint_every, bases={},
                     backend=self.backend)
        check_budgets(cells)
        sweep = Sweep(self.name, cells, (), "custom grid (scn sweep)")
        check_archive(self.archive)
        if self.dry_run:
            print_plan(sweep, self.out, self.json, self.archive)
            return
        check_envs(sweep)
        _run_sweep(sweep, self.out, self.executor, self.workers, self.ray_address,
                   self.ray_files, self.ray_runtime_env, self.archive).raise_for_failures()


@dataclass(frozen=True)
class ExperimentListCmd:
    """List the paper's experiment sets: name, what it reproduces, default grid."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.experiments.sets import EXPERIMENTS, grid_size

        width = max(len(n) for n in EXPERIMENTS)
        for name, s in EXPERIMENTS.items():
            presets = f"; presets: {', '.join(s.presets)}" if s.presets else ""
            print(f"{name:<{width}}  {s.reproduces}; default: {grid_size(s.sweep())}{presets}")


@dataclass(frozen=True)
class ExperimentRunOptions:
    """Run one of the paper's experiment sets (scn experiment list), then write its report.

    Defaults are the paper's (2M steps, seeds 1..5); flags narrow or widen the grid. A set's
    trainer settings are for its own envs: an Atari game trains with PPO's Atari settings in
    every set. Rerunning the same command skips finished runs and resumes interrupted ones.
    """

    name: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="NAME")]
    """Experiment set, e.g. scn-vs-mlp."""
    preset: str | None = None
    """Named option preset, e.g. quick for scn-vs-mlp (explicit flags override it)."""
    budget: int | None = None
    """Env steps per run (default: the set's, 2M for most)."""
    seeds: tuple[str, ...] | None = None
    """Seeds, e.g. --seeds 1,2,3 (default 1..5)."""
    envs: tuple[str, ...] | None = None
    """Env ids, e.g. --envs HalfCheetah-v5,Hopper-v5, or groups: mujoco, roboschool, paper (both)
    (default: the set's)."""
    algos: tuple[str, ...] | None = None
    """Trainers to keep, e.g. --algos ppo (default: the set's)."""
    sizes: tuple[str, ...] | None = None
    """scn-vs-mlp: hidden sizes to sweep, e.g. --sizes 64,32,16,8,4 (Table 1)."""
    policies: tuple[str, ...] | None = None
    """atari: policy specs to add to SCN-8, MLP-512 and MLP-8, e.g. --policies scn-4."""
    executor: Literal["local", "ray", "inline"] = "local"
    """local: worker processes on this machine; ray: Ray tasks (a local Ray or a cluster);
    inline: one run at a time in this process (debugging)."""
    workers: int | None = None
    """Runs trained at once (default: local, the CPU count; ray, the cluster's CPUs)."""
    ray_address: str | None = None
    """With --executor ray: 'auto' or HOST:PORT joins a cluster; None starts a local Ray."""
    ray_files: Literal["auto", "ship", "shared"] | None = None
    """With --executor ray: shared: nodes see --out; ship: runs train on each node's disk and
    come back through Ray; auto (default): each node checks."""
    ray_runtime_env: str | None = None
    """With --executor ray: a Ray runtime_env as JSON for every run, how nodes get scn's extras,
    e.g. '{"pip": ["scn[mujoco]"]}'."""
    out: str | None = None
    """Runs directory (default runs/NAME)."""
    dry_run: bool = False
    """Print the planned runs, their full configs (every field) and what the sweep would do with
    each (start, resume, skip: finished or in --archive, busy, refuse), then the evaluations;
    write nothing."""
    json: bool = False
    """With --dry-run: print the plan as JSON."""
    report: bool = True
    """Write the report to OUT/report/ at the end."""
    checkpoint_every: int | None = None
    """Checkpoint every N iterations / generations (default: the set's, 10)."""
    archive: str | None = None
    """A results archive (scn archive): skip the cells it holds finished with these settings."""
    reference: str | None = None
    """A results archive whose runs of the same cells and settings the report shows apart,
    labelled (default: of the committed archives results/NAME and results/NAME-* in the working
    directory, the one with the most such cells)."""

    def run(self, given: Mapping[str, frozenset[str]]) -> None:
        from scn.experiments.sets import check_envs, get_set

        experiment = get_set(self.name)
        sweep = experiment.sweep(
            self.preset, budget=self.budget, seeds=_int_list(self.seeds, "--seeds"),
            envs=_str_list(self.envs), algos=_str_list(self.algos),
            sizes=_int_list(self.sizes, "--sizes"), policies=_str_list(self.policies),
            overrides=explicit_overrides(self, given) or None,
            checkpoint_every=self.checkpoint_every)
        check_budgets(sweep.cells)
        out = self.out or f"runs/{self.name}"
        check_archive(self.archive)
        if self.dry_run:
            print_plan(sweep, out, self.json, self.archive)
            return
        check_envs(sweep, experiment.needs)
        result = _run_sweep(sweep, out, self.executor, self.workers, self.ray_address,
                            self.ray_files, self.ray_runtime_env, self.archive)
        if self.report:  # of whatever finished, also when some runs failed
            if _report_available():
                from scn.experiments.report import write_report

                reference = ([Path(self.reference)] if self.reference else
                             default_references(self.name))
                try:
                    path = write_report(Path(out), Path(out) / "report", reference=reference)
                    print(f"report: {path}")
                except ScnError as e:  # e.g. a missing extra: the runs are still all there
                    print(f"scn: warning: report not written: {e} (scn report {out} writes it "
                          "later)", file=sys.stderr)
            else:
                print("report: skipped (scn.experiments.report is not in this version)")
        result.raise_for_failures()


@dataclass(frozen=True)
class ExperimentGroup:
    """The paper's experiment sets: list them, or run one."""

    def run(self, given: Mapping[str, frozenset[str]]) -> None:
        self.cmd.run(given)  # type: ignore[attr-defined]  (the field is added in commands())


def _with_trainers(base: type, name: str, what: str, algo: bool = False) -> type:
    """``base`` plus one ``--NAME.*`` group per registered trainer (and ``--algo``)."""
    extra = ([algo_field()] if algo else []) + trainer_fields(what)
    return make_dataclass(name, extra, bases=(base,), frozen=True)


def train_cmd() -> type:
    """``scn train``'s dataclass for the trainers registered now."""
    return _with_trainers(TrainOptions, "TrainCmd", "hyperparameters", algo=True)


def commands() -> Any:
    """The subcommands, built from the trainer registry when ``main`` runs."""
    train = train_cmd()
    sweep = _with_trainers(SweepOptions, "SweepCmd", "settings of every run")
    experiment_run = _with_trainers(ExperimentRunOptions, "ExperimentRunCmd",
                                    "settings that replace the set's")

    group = tyro.conf.OmitSubcommandPrefixes[
        Annotated[ExperimentListCmd, tyro.conf.subcommand("list")]
        | Annotated[experiment_run, tyro.conf.subcommand("run")]  # type: ignore
    ]
    experiment = make_dataclass("ExperimentCmd", [("cmd", group)], bases=(ExperimentGroup,),
                                frozen=True)
    return (
        Annotated[train, tyro.conf.subcommand("train")]  # type: ignore
        | Annotated[EvalCmd, tyro.conf.subcommand("eval")]
        | Annotated[VerifyCmd, tyro.conf.subcommand("verify")]
        | Annotated[ParamsCmd, tyro.conf.subcommand("params")]
        | Annotated[DemoCmd, tyro.conf.subcommand("demo")]
        | Annotated[sweep, tyro.conf.subcommand("sweep")]  # type: ignore
        | Annotated[experiment, tyro.conf.subcommand("experiment")]  # type: ignore
        | Annotated[ReportCmd, tyro.conf.subcommand("report")]
        | Annotated[ArchiveCmd, tyro.conf.subcommand("archive")]
        | Annotated[BenchCmd, tyro.conf.subcommand("bench")]
        | Annotated[RenderCmd, tyro.conf.subcommand("render")]
        | Annotated[AssetsCmd, tyro.conf.subcommand("assets")]
    )


@dataclass(frozen=True)
class ReportCmd:
    """Write the paper's tables and figures for a runs directory (report.md, CSV, PNG; with
    --html also report.html, the same as an interactive page)."""

    runs_dir: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="RUNS_DIR")]
    """A runs directory, e.g. runs/scn-vs-mlp."""
    out: str | None = None
    """Output directory (default RUNS_DIR/report)."""
    atari_tolerance: float = 0.05
    """Atari Table 3: SCN-8 wins a game when it scores at least MLP-512 minus this fraction of
    the game's human - random gap ("similar counts as an SCN win"; docs/results/atari.md says
    why)."""
    reference: str | None = None
    """A results archive (scn archive) whose runs of the same cells are shown apart, labelled."""
    html: bool = False
    """Also OUT/report.html: interactive learning curves and sortable tables, a static page that
    opens from the file system (plotly.min.js beside it)."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        if self.reference is not None and not Path(self.reference).is_dir():
            raise ScnError(f"--reference {self.reference} is not a directory: give a results "
                           "archive written by scn archive")
        if not _report_available():
            raise ScnError("scn report needs scn.experiments.report, which this version of scn "
                           "does not have")
        from scn.experiments.report import write_report

        out = Path(self.out) if self.out is not None else Path(self.runs_dir) / "report"
        with os_errors_in(f"writing the report to {out}"):
            path = write_report(Path(self.runs_dir), out, require_runs=True,
                                reference=None if self.reference is None else
                                Path(self.reference), atari_tolerance=self.atari_tolerance,
                                page=self.html)
        print(f"report: {path}" + (f", {path.with_name('report.html')}" if self.html else ""))


@dataclass(frozen=True)
class ArchiveCmd:
    """Add the finished runs of a runs directory to a results archive (compact, for git).

    Per run: config.json, summary.json, policy.scn and the episode and progress logs gzipped;
    with the evaluations and the sweep manifest. scn report reads an archive like a runs
    directory; scn sweep / experiment run --archive DEST skip the cells it holds. A run already
    archived with other contents is refused (nothing is written).
    """

    runs_dir: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="RUNS_DIR")]
    """A runs directory, e.g. runs/scn-vs-mlp."""
    dest: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="DEST")]
    """The archive folder, e.g. results/scn-vs-mlp (created)."""
    with_videos: bool = False
    """Also each run's videos/ (scn train --capture-video), added to runs archived without."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.experiments.archive import archive_runs

        with os_errors_in(f"archiving into {self.dest}"):
            result = archive_runs(self.runs_dir, self.dest, self.with_videos)
        print(result.summary_line(Path(self.dest)))


@dataclass(frozen=True)
class BenchEnvCmd:
    """Raw simulation steps/s of an env id with random actions (no policy, no learning).

    JAX-native ids run num-envs batched envs in one jitted lax.scan (after a warm-up call);
    other ids step num-envs Gymnasium envs in a loop, or one envpool instance.
    """

    env: str
    """Env id, e.g. scn/Merge-v1 or HalfCheetah-v5."""
    num_envs: int = 1
    """Envs stepped together."""
    steps: int = 1000
    """Steps per env to time."""
    backend: Literal["auto", "gymnasium", "envpool", "jax"] = "auto"
    """auto: jax for JAX-native ids, gymnasium otherwise."""
    seed: int = 0
    """Seed of the resets and the random actions."""
    json: bool = False
    """Print JSON."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.bench import bench_env

        if self.seed < 0:
            raise ScnError("--seed must be non-negative")
        r = bench_env(self.env, self.num_envs, self.steps, self.backend, self.seed)
        out = {"env_id": r.env_id, "backend": r.backend, "num_envs": r.num_envs,
               "steps": r.steps, "seconds": r.seconds, "steps_per_second": r.steps_per_second}
        if self.json:
            print(json.dumps(out, indent=2))
        else:
            print(f"{r.env_id} ({r.backend}, {r.num_envs} envs): {r.steps_per_second:,.0f} "
                  f"env steps/s ({r.steps:,} steps in {r.seconds:.2f} s)")


@dataclass(frozen=True)
class BenchPolicyCmd:
    """Microseconds per policy call from a host loop: the numpy inference path vs a jitted call."""

    policy: str = "scn-16"
    """Policy spec."""
    obs_dim: int = 17
    """Observation size (17: HalfCheetah-v5)."""
    act_dim: int = 6
    """Action size."""
    batch: int = 1
    """Observations per call."""
    algo: Literal["ppo", "es"] = "ppo"
    """Trainer family (decides the default depth)."""
    repeats: int = 2000
    """Calls timed."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.bench import bench_policy

        if self.obs_dim < 1 or self.act_dim < 1:
            raise ScnError("--obs-dim and --act-dim must be positive")
        r = bench_policy(self.policy, self.obs_dim, self.act_dim, self.batch, self.algo,
                         self.repeats)
        print(f"{r['policy']} batch {r['batch']}: numpy {r['numpy_us']:.1f} us/call, jitted JAX "
              f"{r['jax_us']:.1f} us/call")


@dataclass(frozen=True)
class BenchCmd:
    """Speed measurements: raw env steps/s, policy call cost."""

    cmd: tyro.conf.OmitSubcommandPrefixes[
        Annotated[BenchEnvCmd, tyro.conf.subcommand("env")]
        | Annotated[BenchPolicyCmd, tyro.conf.subcommand("policy")]
    ]

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        self.cmd.run()


@dataclass(frozen=True)
class AssetsCmd:
    """Files some envs need that no package installs: scn assets fetch roboschool downloads them
    into the user cache ($SCN_ASSETS_DIR, else $XDG_CACHE_HOME/scn/assets, else
    ~/.cache/scn/assets).

    roboschool: the Atlas robot model of scn/AtlasForwardWalkBulletEnv-v0, from Roboschool's
    1.0.34 wheel on PyPI (pip download, hash checked, nothing installed).
    """

    action: Annotated[tyro.conf.Positional[Literal["fetch"]], tyro.conf.arg(metavar="fetch")]
    """fetch: download and unpack into the cache."""
    name: Annotated[tyro.conf.Positional[Literal["roboschool"]], tyro.conf.arg(metavar="NAME")]
    """The asset set: roboschool."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.envs.pybullet.assets import assets_root, fetch_roboschool

        with os_errors_in(f"writing the asset cache {assets_root()}"):
            path = fetch_roboschool()
        print(f"{self.name}: the Atlas robot model is in {path}")


@dataclass(frozen=True)
class RenderCmd:
    """Play a trained policy (or random actions) and write a GIF, an MP4 or a PNG strip, with the
    time and return on every frame: MuJoCo and PyBullet tasks, Atari games, the driving envs.

    scn render RUN_DIR --out FILE.gif plays the run's deterministic policy (the episode scn eval
    --seed S scores); scn render --env HalfCheetah-v5 --random --out FILE.mp4 shows random
    actions (Atari: one whole game). MuJoCo renders with headless OpenGL (EGL or OSMesa, chosen
    by itself; MUJOCO_GL overrides), PyBullet with its own software renderer.
    """

    run_dir: Annotated[tyro.conf.Positional[str | None], tyro.conf.arg(metavar="RUN_DIR")] = None
    """A finished run directory."""
    out: str = "episode.gif"
    """Output file: .gif (animation), .mp4 (H.264 video) or .png (a strip of frames)."""
    env: str | None = None
    """Env id, with --random (default: the run's env)."""
    random: bool = False
    """Random actions instead of a trained policy."""
    seed: int = 0
    """Seed of the episode."""
    max_steps: int | None = None
    """Stop after this many steps (default: the episode's end)."""
    seconds: float | None = None
    """Stop after this many simulated seconds (default: the episode's end)."""
    size: tuple[int, int] | None = None
    """Frame WIDTH HEIGHT in pixels (default: the env's own; MuJoCo 480 480, PyBullet 320 240)."""
    fps: float = 30.0
    """At most this many frames per second: steps are skipped to keep real time."""

    def run(self, given: Mapping[str, frozenset[str]] | None = None) -> None:
        from scn.render import render_episode

        if (self.run_dir is None) == (not self.random):
            raise ScnError("give RUN_DIR, or --env ENV_ID --random (not both)")
        if self.seed < 0:
            raise ScnError("--seed must be non-negative")
        with os_errors_in(f"writing {self.out}"):
            info = render_episode(self.out, run_dir=self.run_dir, env_id=self.env,
                                  seed=self.seed, max_steps=self.max_steps,
                                  seconds=self.seconds, size=self.size, fps=self.fps)
        print(f"{self.out}: {info['steps']} steps, return {info['return']:.1f} "
              f"({info['outcome']}), {info['frames']} frames")


def enable_compilation_cache() -> None:
    """JAX's persistent compilation cache, in ``$XDG_CACHE_HOME/scn/jax`` (``~/.cache/scn/jax``),
    at most 2 GiB: a run repeating another's shapes (the next seed, a resumption) skips the
    compilations (docs/benchmarks.md has the saving). ``JAX_COMPILATION_CACHE_DIR`` picks another
    directory; ``SCN_COMPILATION_CACHE=0`` turns it off."""
    import jax

    if os.environ.get("SCN_COMPILATION_CACHE", "1") == "0" or jax.config.jax_compilation_cache_dir:
        return
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    jax.config.update("jax_compilation_cache_dir", str(root / "scn" / "jax"))
    jax.config.update("jax_compilation_cache_max_size", 2 << 30)


def limit_blas_threads() -> None:
    """One OpenBLAS thread unless ``OPENBLAS_NUM_THREADS`` says otherwise; before numpy or jax
    loads it. jaxlib's LAPACK calls on the CPU (K-FAC's eigendecompositions in ACKTR) run on the
    OpenBLAS scipy ships, whose idle workers spin and take the cores from XLA's threads and from
    other trainings (docs/benchmarks.md, benchmarks/sweep_threads.py). A sweep's runs inherit
    it."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``scn`` console script."""
    limit_blas_threads()
    enable_compilation_cache()
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        cmd = tyro.cli(commands(), args=argv, prog="scn",
                       description="Structured Control Nets: policies, trainers, experiments.")
        cmd.run(given_config_flags(argv))
    except SystemExit:  # tyro: --help (0) or a parse error (2), its own report printed
        _flush_stdout()
        raise
    except BrokenPipeError as e:
        if not _stdout_closed():
            _fail(os_error_line(e))
        _quiet_exit()
    except ScnError as e:
        _fail(str(e))
    except OSError as e:  # not a ScnError where it happened: still one line
        _fail(os_error_line(e))
    except json.JSONDecodeError as e:
        _fail(f"a file this command reads is not valid JSON ({e}); restore or remove it")
    except UnicodeDecodeError as e:
        _fail(f"a file this command reads is not text ({e}); restore or remove it")
    except KeyboardInterrupt:
        _flush_stdout()
        print("scn: interrupted", file=sys.stderr)
        sys.exit(130)
    _flush_stdout()


def _fail(message: str) -> None:
    """``scn: error: MESSAGE`` as one line on stderr, exit code 2."""
    _flush_stdout()
    print(f"scn: error: {' '.join(message.splitlines())}", file=sys.stderr)
    sys.exit(2)


def _flush_stdout() -> None:
    """Flush stdout now, while a closed pipe can still be told from a bug."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _quiet_exit()


def _stdout_closed() -> bool:
    """Whether the reader of stdout has gone (a broken pipe that is stdout's, not another's)."""
    try:
        import select

        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll, or stdout is not a real file
        return True


def _quiet_exit() -> None:
    """The reader of stdout has gone (``scn --help | head -1``): stop without a word, as a
    SIGPIPE would (exit code 141), and keep Python from failing again on its final flush."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):
        pass
    sys.exit(128 + 13)


if __name__ == "__main__":
    # `python -m scn.cli`: run the imported module's main, whose classes live in `scn.cli`, so
    # that tyro resolves their annotations there even when `__main__` is another module's
    # (`python -m cProfile -m scn.cli` runs this file without making it `sys.modules["__main__"]`)
    from scn.cli import main as _main

    _main()
