"""The README's main job: PPO trains SCN-16 and MLP-64 on a MuJoCo task, then compares them.

Each policy is one run directory under ``out`` (rerunning skips finished runs and resumes
interrupted ones). The job ends with a table (parameters, final and average episodic reward, wall
time) and the learning curves as numbers: the mean return of the training episodes that ended in
each tenth of the budget.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from scn.envs import env_spaces
from scn.policies import count_params, make_policy
from scn.rundir import is_run_dir, read_episodes, run_path
from scn.trainers import RunSpec, train
from scn.trainers.base import base_config


@dataclass(frozen=True)
class DemoConfig:
    """PPO, SCN-16 vs MLP-64, with the settings ``scn train`` gives the env (Baselines ppo2's
    defaults; ``scn.trainers.base.base_config``)."""

    env: str = "HalfCheetah-v5"
    """Env id."""
    policies: tuple[str, ...] = ("scn-16", "mlp-64")
    """Policy specs to compare."""
    total_timesteps: int = 500_000
    """Budget per policy."""
    seed: int = 1
    """Seed."""
    out: str = "runs/demo"
    """Root of the run directories."""


def learning_curve(run_dir: Path, total: int, bins: int = 10) -> list[float]:
    """Mean return of the episodes ending in each of ``bins`` equal slices of the budget."""
    steps, rets = read_episodes(run_dir)
    curve = []
    for lo, hi in itertools.pairwise(np.linspace(0, total, bins + 1)):
        inside = rets[(steps > lo) & (steps <= hi)]
        curve.append(float(inside.mean()) if inside.size else float("nan"))
    return curve


def run_demo(cfg: DemoConfig, progress: Callable | None = None) -> list[dict]:
    summaries = []
    obs_space, act_space = env_spaces(cfg.env)
    for policy in cfg.policies:
        out = Path(cfg.out) / run_path(cfg.env, "ppo", policy, cfg.seed)
        print(f"training {policy} on {cfg.env} for {cfg.total_timesteps} steps -> {out}")
        summary = asdict(train(RunSpec(cfg.env, policy, cfg.seed, cfg.total_timesteps),
                               base_config("ppo", cfg.env), str(out), resume=is_run_dir(out),
                               progress=progress))
        n = count_params(make_policy(policy, "ppo", obs_space, act_space))
        summaries.append({**summary, "params": n.network, "run_dir": str(out),
                          "curve": learning_curve(out, summary["timesteps"])})
    print(f"\nPPO on {cfg.env}, seed {cfg.seed}, {summaries[0]['timesteps']} steps per policy")
    print(f"{'policy':<8} {'params':>7} {'final':>8} {'average':>8} {'wall s':>7} {'steps/s':>8}")
    for s in summaries:
        print(f"{s['policy']:<8} {s['params']:>7} {s['final_reward']:>8.0f} "
              f"{s['average_episodic_reward']:>8.0f} {s['wall_time_s']:>7.0f} "
              f"{s['steps_per_second']:>8.0f}")
    print("\nlearning curve: mean training-episode return in each tenth of the budget")
    for s in summaries:
        print(f"{s['policy']:<8} " + " ".join(f"{r:>6.0f}" for r in s["curve"]))
    print("\nfinal = mean of the last 100 training episodes; average = mean over all of them "
          "(the paper's metrics). Run directories hold progress.csv, episodes.csv, TensorBoard "
          "events and policy.scn (scn eval RUN_DIR).")
    return summaries
