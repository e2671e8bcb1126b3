"""Test-time evaluation of a trained policy, with the paper's noise injection (experiment set 2).

The policy acts deterministically (Gaussian mean, argmax, ES output). Gaussian noise of std
``action_noise`` is added to the action before it is clipped to the action space; noise of std
``obs_noise`` is added to the raw observation the env returns, before the policy's own
normalisation (a noisy sensor). Noise is drawn at test time only.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from scn.envs import make_env
from scn.errors import ScnError
from scn.policies import InferencePolicy, load_policy
from scn.policies.modules import View


@dataclass(frozen=True)
class EvalResult:
    returns: list[float]
    lengths: list[int]

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))


def evaluate(policy: InferencePolicy, env_id: str, episodes: int = 10, action_noise: float = 0.0,
             obs_noise: float = 0.0, view: View = "full", seed: int = 0,
             env: gym.Env | None = None) -> EvalResult:
    """Run ``episodes`` episodes (reset seeds ``seed, seed + 1, ...``) and return their returns.

    ``env``: an already made ``env_id`` env to reuse (left open); by default one is made and closed.
    """
    if episodes < 1:
        raise ScnError(f"--episodes must be at least 1, got {episodes}")
    if action_noise < 0 or obs_noise < 0:
        raise ScnError("noise std must be non-negative")
    policy.policy.check_view(view)
    owned = env is None
    env = make_env(env_id) if owned else env
    rng = np.random.default_rng(seed)
    dt = float(getattr(env.unwrapped, "dt", 1.0))
    box = policy.policy.action.kind == "box"
    if action_noise and not box:
        raise ScnError("--action-noise needs a continuous action space")
    low, high = (np.asarray(policy.policy.action.low), np.asarray(policy.policy.action.high)) \
        if box else (None, None)
    returns, lengths = [], []
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=seed + i)
            total, steps, done = 0.0, 0, False
            while not done:
                if obs_noise:
                    obs = obs + obs_noise * rng.standard_normal(np.shape(obs))
                if box:
                    action = policy.raw(obs, steps * dt, view)
                    if action_noise:
                        action = action + action_noise * rng.standard_normal(action.shape)
                    action = np.clip(action, low, high)
                else:
                    action = int(policy.act(obs, steps * dt, view))
                obs, reward, terminated, truncated, _ = env.step(action)
                total, steps = total + float(reward), steps + 1
                done = terminated or truncated
            returns.append(total)
            lengths.append(steps)
    finally:
        if owned:
            env.close()
    return EvalResult(returns, lengths)


def load_run(run_dir: str | Path) -> tuple[InferencePolicy, dict]:
    """The trained policy of a finished run directory and its config."""
    run_dir = Path(run_dir)
    config_path, policy_path = run_dir / "config.json", run_dir / "policy.scn"
    if not config_path.is_file():
        raise ScnError(f"{run_dir} is not a run directory (no config.json)")
    if not policy_path.is_file():
        raise ScnError(f"{run_dir} has no policy.scn yet: the run has not finished "
                       "(continue it with scn train ... --resume)")
    return load_policy(policy_path), json.loads(config_path.read_text())
