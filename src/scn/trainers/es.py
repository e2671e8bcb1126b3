"""OpenAI-ES (Salimans et al. 2017) with the paper's settings, for every deterministic policy spec.

Each generation: draw one noise seed and one episode seed per mirrored pair; an evaluator plays
one episode for each member ``theta +- sigma eps_i`` (perturbations regenerated from seeds, never
shipped); returns are centered-ranked jointly; the ES gradient feeds Adam together with an L2
term; observation statistics from a random 1% of the rollouts are merged into the normaliser that
the next generation uses. The unperturbed policy plays one extra episode per generation, logged
and never used. The budget counts the population's env steps.

The update is written here rather than taken from evosax: evosax's ``Open_ES.ask`` materialises
the whole perturbed population on the driver, while our evaluators regenerate perturbations from
seeds in the workers; what is left (ranks, mirrored estimate, optax Adam) is a dozen lines.
ES always sees a flat parameter vector (``scn.policies.ravel``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from typing import Any, Literal

import jax
import numpy as np
import optax
from flax import serialization

from scn.envs import make_env
from scn.errors import ScnError
from scn.experiments.runs import RunDir
from scn.policies import make_policy
from scn.running_stats import RunningMeanStd
from scn.trainers.common import restore_layout


def centered_ranks(x: np.ndarray) -> np.ndarray:
    """Fitness shaping: the rank of each entry mapped linearly onto ``[-0.5, 0.5]``.

    Ties are ranked by position (stable sort). ``x`` may have any shape; ranks are over all entries.
    """
    flat = np.asarray(x).ravel()
    ranks = np.empty(flat.size, np.float64)
    ranks[np.argsort(flat, kind="stable")] = np.arange(flat.size)
    return (ranks / max(flat.size - 1, 1) - 0.5).reshape(np.shape(x))


def mirrored_gradient(noise: np.ndarray, returns_pos: np.ndarray,
                      returns_neg: np.ndarray) -> np.ndarray:
    """Ascent direction from mirrored pairs ``theta +- sigma * noise[i]``.

    As in Salimans et al.: returns of all ``2 h`` members are centered-ranked jointly, then
    ``g = sum_i (rank+_i - rank-_i) noise_i / (2 h)``. The ``1 / sigma`` factor is left to the
    learning rate, so the L2 coefficient (0.005) has the scale it had there.

    Args:
        noise: ``[h, n_params]`` standard-normal perturbations.
        returns_pos: ``[h]`` returns of ``theta + sigma * noise``.
        returns_neg: ``[h]`` returns of ``theta - sigma * noise``.
    Returns:
        ``[n_params]`` estimate of the gradient of the shaped return.
    """
    shaped = centered_ranks(np.stack([returns_pos, returns_neg], axis=1))  # [h, 2]
    weights = shaped[:, 0] - shaped[:, 1]
    return weights @ noise / shaped.size


# -- the trainer -------------------------------------------------------------------------------
@dataclass(frozen=True)
class ESConfig:
    """OpenAI-ES hyperparameters; defaults are the paper's (sigma 0.1, lr 0.01, 30 workers with one
    mirrored pair each) and Salimans et al.'s (Adam, L2 0.005, obs statistics from 1% of rollouts).
    """

    population: int = 60
    """Members per generation (even: mirrored pairs)."""
    sigma: float = 0.1
    """Perturbation std."""
    learning_rate: float = 0.01
    """Adam step size on the ES gradient."""
    l2_coef: float = 0.005
    """L2 coefficient added to the (negated) ES gradient."""
    obs_norm_prob: float = 0.01
    """Probability that a member's rollout contributes to the observation statistics."""
    obs_clip: float = 5.0
    """Clip normalised observations to +-obs_clip."""
    episodes: int = 1
    """Episodes per member; its fitness is their mean return (both members of a mirrored pair
    play the same ones). Less noise per generation, for as many env steps as that many times the
    members."""
    evaluator: Literal["serial", "process", "ray", "jax"] = "serial"
    """Where members are evaluated: this process, local worker processes, Ray actors, or (for
    JAX-native envs) inside XLA, the whole population as one batch of envs."""
    num_workers: int = 2
    """Worker processes / Ray actors (process and ray evaluators)."""
    ray_address: str | None = None
    """Ray cluster to join ('auto' for the local cluster's head); None starts a local Ray."""

    def check(self) -> None:
        if self.population < 2 or self.population % 2:
            raise ScnError(f"--es.population must be a positive even number (mirrored pairs), "
                           f"got {self.population}")
        if not self.sigma > 0:
            raise ScnError(f"--es.sigma must be positive, got {self.sigma}")
        if not self.learning_rate > 0:
            raise ScnError(f"--es.learning-rate must be positive, got {self.learning_rate}")
        if self.num_workers < 1:
            raise ScnError(f"--es.num-workers must be at least 1, got {self.num_workers}")
        if self.episodes < 1:
            raise ScnError(f"--es.episodes must be at least 1, got {self.episodes}")
        if not 0 <= self.obs_norm_prob <= 1:
            raise ScnError("--es.obs-norm-prob must be in [0, 1]")


def make_evaluator(cfg: ESConfig, env_id: str, policy_spec: str):
    from scn.trainers import evaluators

    if cfg.evaluator == "serial":
        return evaluators.SerialEvaluator(env_id, policy_spec)
    if cfg.evaluator == "process":
        return evaluators.ProcessEvaluator(env_id, policy_spec, cfg.num_workers)
    if cfg.evaluator == "jax":
        from scn.envs import is_jax_env, jax_env_ids
        from scn.trainers.jax_collector import JaxEvaluator

        if not is_jax_env(env_id):
            raise ScnError(f"--es.evaluator jax needs a JAX-native env ({', '.join(jax_env_ids())})"
                           f"; {env_id} runs with serial, process or ray")
        return JaxEvaluator(env_id, policy_spec)
    from scn.trainers.ray_evaluator import RayEvaluator

    return RayEvaluator(env_id, policy_spec, cfg.num_workers, cfg.ray_address)


def merge_obs_stats(stats: RunningMeanStd, res) -> RunningMeanStd:
    """Add the recorded members' observations, in member order (the same on every backend)."""
    for count, s, sq in zip(res.obs_count, res.obs_sum, res.obs_sumsq, strict=True):
        if count > 0:
            mean = s / count
            stats = stats.merge(RunningMeanStd(mean, np.maximum(sq / count - mean * mean, 0.0),
                                               float(count)))
    return stats


def train_es(run, cfg: ESConfig, out: str, resume: bool = False, progress=None) -> dict[str, Any]:
    """Train with OpenAI-ES, logging to the run directory ``out``; returns the summary.

    ``run`` is a ``scn.trainers.ppo.RunSpec``; its ``checkpoint_every`` counts generations.
    """
    run.check()
    cfg.check()
    env = make_env(run.env_id)  # validates the env id before anything is written
    try:
        policy = make_policy(run.policy, "es", env.observation_space, env.action_space)
        if policy.spec.cnn:
            raise ScnError(f"ES evaluates populations with the numpy forward, which has no CNN: "
                           f"{policy.spec.name} is not available for ES")
        if run.backend != "gymnasium":
            raise ScnError("ES evaluators step Gymnasium envs: drop --backend envpool")
        rundir = RunDir(out, {"algo": "es", **asdict(run), "es": asdict(cfg)}, resume=resume)
        if rundir.finished:
            return json.loads((rundir.path / "summary.json").read_text())
        checkpoint = rundir.load_checkpoint() if resume else None
        evaluator = make_evaluator(cfg, run.env_id, run.policy)
        try:
            return _train_es(run, cfg, policy, env, rundir, evaluator, checkpoint, progress)
        finally:
            evaluator.close()
            rundir.close()
    finally:
        env.close()


def _train_es(run, cfg, policy, env, rundir, evaluator, checkpoint, progress):
    from scn.evaluate import evaluate
    from scn.policies import InferencePolicy, ravel, save_policy
    from scn.trainers.evaluators import Task, perturbation

    flat, unravel = ravel(policy.init(jax.random.key(run.seed)))
    theta = np.asarray(flat, np.float32)
    optimizer = optax.adam(cfg.learning_rate)
    opt_state = optimizer.init(theta)
    stats = RunningMeanStd.zeros(policy.obs_shape, epsilon=1e-2)
    rng = np.random.default_rng(run.seed)
    h = cfg.population // 2
    generation, timesteps, wall_before = 0, 0, 0.0
    if checkpoint is not None:
        ck = checkpoint["state"]
        theta = np.asarray(ck["theta"], np.float32)
        opt_state = restore_layout(opt_state, ck["opt_state"], rundir.latest)
        stats = RunningMeanStd.from_dict(ck["obs_norm"])
        rng.bit_generator.state = json.loads(ck["rng"])
        generation, timesteps, wall_before = ck["generation"], checkpoint["timesteps"], ck["wall"]
    rundir.open_logs(checkpoint)
    start, wall = time.perf_counter(), wall_before
    while timesteps < run.total_timesteps:
        gen_start = time.perf_counter()
        noise_seeds = rng.integers(2**31, size=h)
        played = [evaluator.evaluate(Task(
            theta, cfg.sigma, noise_seeds, rng.integers(2**31, size=h),
            rng.random(cfg.population) < cfg.obs_norm_prob, stats.mean, stats.var, cfg.obs_clip))
            for _ in range(cfg.episodes)]
        fitness = np.mean([res.returns for res in played], axis=0)
        noise = np.stack([perturbation(s, theta.size) for s in noise_seeds])
        grad = mirrored_gradient(noise, fitness[:h], fitness[h:]).astype(np.float32)
        updates, opt_state = optimizer.update(-grad + cfg.l2_coef * theta, opt_state)
        theta = np.asarray(optax.apply_updates(theta, updates), np.float32)
        for res in played:
            stats = merge_obs_stats(stats, res)
        returns = np.concatenate([res.returns for res in played])
        lengths = np.concatenate([res.lengths for res in played])
        # one episode of the unperturbed policy: logged as eval/theta_return, never used
        probe = evaluate(InferencePolicy(policy, unravel(theta), stats, cfg.obs_clip),
                         run.env_id, episodes=1, seed=int(rng.integers(2**31)), env=env)
        theta_ret, theta_len = probe.returns[0], probe.lengths[0]
        generation += 1
        timesteps += int(lengths.sum())
        rundir.log_episodes([(timesteps, r, int(n)) for r, n in
                             zip(returns, lengths, strict=True)])
        wall = wall_before + time.perf_counter() - start
        sps = lengths.sum() / (time.perf_counter() - gen_start)
        row = {"generation": generation, "timesteps": timesteps,
               "episodes": len(rundir.episode_returns), "pop_return_mean": returns.mean(),
               "pop_return_max": fitness.max(), "theta_return": theta_ret,
               "theta_length": theta_len, "grad_norm": float(np.linalg.norm(grad)),
               "theta_norm": float(np.linalg.norm(theta)), "sps": sps, "wall_s": wall}
        rundir.log_progress(row, {"charts/pop_return_mean": row["pop_return_mean"],
                                  "eval/theta_return": theta_ret, "charts/SPS": sps,
                                  "losses/grad_norm": row["grad_norm"]}, timesteps)
        done = timesteps >= run.total_timesteps
        if generation % run.checkpoint_every == 0 or done:
            rundir.save_checkpoint({"theta": theta, "opt_state": serialization.to_state_dict(
                opt_state), "obs_norm": stats.to_dict(), "rng": json.dumps(
                rng.bit_generator.state), "generation": generation, "wall": wall}, timesteps,
                final=done)
        if progress is not None:
            progress({"timesteps": timesteps, "total": run.total_timesteps, "sps": sps,
                      "recent_return": float(returns.mean())})
    save_policy(rundir.path / "policy.scn", policy, unravel(theta), stats, cfg.obs_clip,
                metadata={"env_id": run.env_id, "timesteps": timesteps})
    return rundir.write_summary({
        "algo": "es", "env_id": run.env_id, "policy": run.policy, "seed": run.seed,
        "timesteps": timesteps, "generations": generation, "wall_time_s": wall,
        "steps_per_second": timesteps / wall if wall > 0 else math.nan})
