"""Test-time evaluation of a trained policy, with the paper's noise injection (experiment set 2).

The policy acts deterministically (Gaussian mean, argmax, ES output), or, ``stochastic``, samples
its action distribution (PPO / ACKTR); the episode loop and the
noise semantics are ``scn.trainers.rollout.play_episodes``. Noise is drawn at test time only.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from scn import rundir
from scn.envs import make_env
from scn.errors import ScnError
from scn.policies import InferencePolicy, load_policy
from scn.policies.modules import View
from scn.trainers.rollout import EpisodeResults, play_episodes


def evaluate(policy: InferencePolicy, env_id: str, episodes: int = 10, action_noise: float = 0.0,
             obs_noise: float = 0.0, view: View = "full", seed: int = 0,
             env: gym.Env | None = None, stochastic: bool = False) -> EpisodeResults:
    """Run ``episodes`` episodes (reset seeds ``seed, seed + 1, ...``) and return their returns.

    ``env``: an already made ``env_id`` env to reuse (left open); by default one is made and closed.
    ``stochastic``: sample actions from the policy's distribution (PPO / ACKTR) instead of
    taking its mean.
    """
    if env is not None:
        return play_episodes(policy, env, episodes, action_noise, obs_noise, view, seed,
                             stochastic)
    env = make_env(env_id)
    try:
        return play_episodes(policy, env, episodes, action_noise, obs_noise, view, seed,
                             stochastic)
    finally:
        env.close()


_REWRITE = ("scn train ... --resume on it writes the file again from the run's final checkpoint "
            "(where the run keeps its checkpoints; an archived run does not)")


def load_run(run_dir: str | Path) -> tuple[InferencePolicy, dict]:
    """The trained policy of a finished run directory and its config. A finished run whose policy
    file is missing or corrupt is told apart from one that has not finished: ``scn train
    --resume`` writes the file again (``scn.trainers.base._finished``)."""
    config = rundir.read_config(run_dir)
    bad = [k for k in ("env_id", "policy") if not isinstance(config.get(k), str)]
    if bad:
        raise ScnError(f"{Path(run_dir) / rundir.CONFIG} is corrupt: it has no {' or '.join(bad)} "
                       "(a run directory's config.json records both)")
    policy_path = Path(run_dir) / rundir.POLICY
    finished = (Path(run_dir) / rundir.SUMMARY).is_file()
    if not policy_path.is_file() and not finished:
        raise ScnError(f"{run_dir} has no {rundir.POLICY} yet: the run has not finished "
                       "(continue it with scn train ... --resume)")
    if not policy_path.is_file():
        raise ScnError(f"{run_dir} has finished, but its {rundir.POLICY} is missing: {_REWRITE}")
    try:
        return load_policy(policy_path), config
    except ScnError as e:
        if not finished:
            raise
        raise ScnError(f"{e}; the run has finished: {_REWRITE}") from e
