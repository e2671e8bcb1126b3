"""The ``scn`` command line: tyro subcommands over frozen dataclasses.

Every user-facing error is a ``ScnError``: one line on stderr, exit code 2, no traceback.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from scn.errors import ScnError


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
    """Train a tiny SCN-16 with ES on CartPole-v1 (about a minute) and print its learning curve."""

    generations: int = 80
    """Number of ES generations."""
    seed: int = 0
    """Seed of every random stream."""

    def run(self) -> None:
        from scn.demo import DemoConfig, run_demo

        if self.generations < 1:
            raise ScnError("--generations must be at least 1")
        if self.seed < 0:
            raise ScnError("--seed must be non-negative")
        run_demo(DemoConfig(generations=self.generations, seed=self.seed))


Command = (
    Annotated[ParamsCmd, tyro.conf.subcommand("params")]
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
