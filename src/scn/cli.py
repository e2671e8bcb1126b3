"""The ``scn`` command line: tyro subcommands over frozen dataclasses.

Every user-facing error is a ``ScnError``: one line on stderr, exit code 2, no traceback.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from scn.errors import ScnError
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig


@dataclass(frozen=True)
class ParamsCmd:
    """Print a policy's exact parameter count; several --policy values print a comparison table.

    Percentages compare network parameters (the Gaussian log-std vector is counted separately).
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

    def run(self) -> None:
        from scn.policies import ActionSpace, count_params, make_policy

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
        rows = []
        for text in self.policy:
            policy = make_policy(text, self.algo, obs_space, act_space)
            n = count_params(policy)
            rows.append({"policy": text, "spec": policy.spec.name, "head": policy.head,
                         "params": n.network, "log_std": n.log_std, "total": n.total})
        for row in rows:
            row["percent_of_first"] = round(100.0 * row["params"] / rows[0]["params"], 2)
        if self.json:
            print(json.dumps(rows, indent=2))
            return
        print_params_table(rows, self.algo)


def print_params_table(rows: list[dict], algo: str) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"parameters ({algo})")
    for col in ("policy", "spec", "params", "log-std", "total", "% of first"):
        table.add_column(col, justify="left" if col in ("policy", "spec") else "right")
    for r in rows:
        table.add_row(r["policy"], r["spec"], str(r["params"]), str(r["log_std"]),
                      str(r["total"]), f"{r['percent_of_first']:.1f}")
    Console(width=100).print(table)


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

    def run(self) -> None:
        from scn.demo import DemoConfig, run_demo

        if self.seed < 0:
            raise ScnError("--seed must be non-negative")
        cfg = DemoConfig(self.env, total_timesteps=self.total_timesteps, seed=self.seed,
                         out=self.out)
        with progress_bar(self.progress) as report:
            run_demo(cfg, report)


@dataclass(frozen=True)
class TrainCmd:
    """Train a policy and write a run directory (config, CSV and TensorBoard logs, checkpoints,
    policy.scn, summary.json). An existing directory is continued with --resume, never overwritten.
    """

    env: str
    """Env id, e.g. HalfCheetah-v5."""
    algo: Literal["ppo", "es", "acktr"] = "ppo"
    """Trainer."""
    policy: str = "scn-16"
    """Policy spec: scn-16, mlp-64, mlp-16, linear, loco-16, scn-32x32, ..."""
    seed: int = 1
    """Seed of every random stream (the paper uses seeds 1..5)."""
    total_timesteps: int = 2_000_000
    """Training budget in env steps (the paper: 2M)."""
    out: str | None = None
    """Run directory; default runs/ENV/ALGO/POLICY/seed-N."""
    resume: bool = False
    """Continue the run in --out from its last checkpoint."""
    backend: Literal["gymnasium", "envpool"] = "gymnasium"
    """Host env backend (envpool: faster C++ envs; resumed runs restart their episodes)."""
    checkpoint_every: int = 10
    """Checkpoint every N iterations / ES generations (and at the end)."""
    progress: bool = True
    """Show a progress bar."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters (Baselines ppo2 MuJoCo defaults)."""
    es: ESConfig = field(default_factory=ESConfig)
    """ES hyperparameters and evaluator (the paper's sigma 0.1, lr 0.01, 30 pairs)."""

    def out_dir(self) -> Path:
        if self.out is not None:
            return Path(self.out)
        return Path("runs") / self.env.replace("/", "_") / self.algo / self.policy / \
            f"seed-{self.seed}"

    def run(self) -> None:
        if self.algo == "acktr":
            raise ScnError("--algo acktr is not available in this version: accepted: ppo, es")
        from scn.trainers.es import train_es
        from scn.trainers.ppo import RunSpec, train_ppo

        spec = RunSpec(self.env, self.policy, self.seed, self.total_timesteps, self.backend,
                       self.checkpoint_every)
        out = self.out_dir()
        with progress_bar(self.progress) as report:
            if self.algo == "ppo":
                summary = train_ppo(spec, self.ppo, str(out), self.resume, report)
            else:
                summary = train_es(spec, self.es, str(out), self.resume, report)
        print(f"{out}: {summary['timesteps']} steps, {summary['episodes']} episodes, "
              f"final reward {summary['final_reward']:.1f}, average episodic reward "
              f"{summary['average_episodic_reward']:.1f}, "
              f"{summary['steps_per_second']:.0f} steps/s")


class progress_bar:  # noqa: N801 (used as a context manager)
    """A rich progress bar fed by the trainers' per-iteration callback."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()

    def __enter__(self):
        if not self.enabled:
            return None
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn("{task.completed:>9,.0f}/{task.total:,.0f} steps"),
                            BarColumn(), TextColumn("{task.fields[sps]:>6.0f} steps/s"),
                            TextColumn("return {task.fields[ret]}"), TimeRemainingColumn())
        self.bar.start()
        self.task = None
        return self.report

    def report(self, info: dict) -> None:
        ret = info["recent_return"]
        ret = f"{ret:8.1f}" if ret != "" else "       -"
        if self.task is None:
            self.task = self.bar.add_task("train", total=info["total"], sps=0.0, ret=ret)
        self.bar.update(self.task, completed=info["timesteps"], sps=info["sps"], ret=ret)

    def __exit__(self, *exc):
        if self.enabled:
            self.bar.stop()
        return False


@dataclass(frozen=True)
class EvalCmd:
    """Run a trained policy deterministically (the Gaussian mean), optionally with test-time
    Gaussian noise on actions or observations, or with one SCN stream alone (SCN-L / SCN-N).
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
    json: bool = False
    """Print JSON."""

    def run(self) -> None:
        from scn.evaluate import evaluate, load_run

        if self.seed < 0:
            raise ScnError("--seed must be non-negative")
        policy, config = load_run(self.run_dir)
        res = evaluate(policy, config["env_id"], self.episodes, self.action_noise, self.obs_noise,
                       self.module, self.seed)
        out = {"run_dir": self.run_dir, "env_id": config["env_id"], "policy": config["policy"],
               "module": self.module, "action_noise": self.action_noise,
               "obs_noise": self.obs_noise, "episodes": self.episodes, "mean_return": res.mean,
               "std_return": res.std, "returns": res.returns}
        if self.json:
            print(json.dumps(out, indent=2))
        else:
            print(f"{config['env_id']} {config['policy']} ({self.module}): return "
                  f"{res.mean:.1f} +- {res.std:.1f} over {self.episodes} episodes "
                  f"(action noise {self.action_noise}, obs noise {self.obs_noise})")


Command = (
    Annotated[TrainCmd, tyro.conf.subcommand("train")]
    | Annotated[EvalCmd, tyro.conf.subcommand("eval")]
    | Annotated[ParamsCmd, tyro.conf.subcommand("params")]
    | Annotated[DemoCmd, tyro.conf.subcommand("demo")]
)


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``scn`` console script."""
    try:
        cmd = tyro.cli(Command, args=argv, prog="scn",
                       description="Structured Control Nets: policies, trainers, experiments.")
        cmd.run()
    except ScnError as e:
        print(f"scn: error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("scn: interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
