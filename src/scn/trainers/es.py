"""OpenAI-ES (Salimans et al. 2017) with the paper's settings, for every deterministic policy spec.

As es-starter (openai/evolution-strategies-starter) runs it. Each generation: draw one noise
seed and one episode seed per mirrored pair; an evaluator plays one episode for each member
``theta +- sigma eps_i`` (perturbations regenerated from seeds, never shipped), with Gaussian
action noise of std 0.01 (es-starter's MuJoCo configurations); returns are centered-ranked
jointly; the ES gradient feeds Adam together with an L2 term; observation statistics from the
rollouts are merged into the normaliser that the next generation uses, whose std is floored at
0.1 (es-starter's ``sqrt(max(var, 1e-2))``). The unperturbed policy plays one
extra noise-free episode per generation (``theta_return``, es-starter's eval rollouts), logged
and never used for the update, and at the end of the run ``final_eval_episodes`` more
(``summary.json``'s ``theta_eval``). The budget counts the population's env steps only.

The update is written here rather than taken from evosax: evosax's ``Open_ES.ask`` materialises
the whole perturbed population on the driver, while our evaluators regenerate perturbations from
seeds in the workers; what is left (ranks, mirrored estimate, optax Adam) is a dozen lines.
ES always sees a flat parameter vector (``scn.policies.ravel``). ``scn.trainers.base.train``
drives ``ESLearner`` one generation per iteration.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import jax
import numpy as np
import optax
from flax import serialization

from scn.envs import make_env
from scn.errors import ScnError
from scn.policies import InferencePolicy, make_policy, ravel, save_policy
from scn.running_stats import RunningMeanStd
from scn.trainers.base import Iteration, RunSpec, Trainer, check_fields
from scn.trainers.common import restore_layout
from scn.trainers.evaluators import Task, perturbation
from scn.trainers.rollout import play_episodes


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


FINAL_EVAL_SEED = 1_000_000
"""First reset seed of the final evaluation (plus 1000 x the run's seed): away from the seeds
that training draws."""


# -- the trainer -------------------------------------------------------------------------------
@dataclass(frozen=True)
class ESConfig:
    """OpenAI-ES hyperparameters; defaults are the paper's (sigma 0.1, lr 0.01, 30 workers with one
    mirrored pair each) and es-starter's (Adam, L2 0.005, action noise 0.01, obs std floor 0.1).
    """

    population: int = 60
    """Members per generation (even: mirrored pairs)."""
    sigma: float = 0.1
    """Perturbation std."""
    learning_rate: float = 0.01
    """Adam step size on the ES gradient."""
    l2_coef: float = 0.005
    """L2 coefficient added to the (negated) ES gradient."""
    obs_norm_prob: float = 1.0
    """Probability that a member's rollout contributes to the observation statistics. es-starter
    records 1% of a generation of at least 10,000 episodes, so at least 100 episodes a generation;
    of our 60 members 1% would be 0.6 and the normaliser would stay at its start for most of a
    run (docs/results/trainers.md), so every rollout contributes."""
    obs_clip: float = 5.0
    """Clip normalised observations to +-obs_clip."""
    obs_min_var: float = 1e-2
    """Floor on the variance the observation std is computed from: ``std = sqrt(max(var,
    obs_min_var))``, es-starter's 1e-2 (std at least 0.1), so near-constant features are not
    blown up to the clip."""
    action_noise: float = 0.01
    """Std of the Gaussian noise added to continuous actions in the population's rollouts
    (es-starter's MuJoCo configurations: 0.01); none in the unperturbed policy's episodes."""
    final_eval_episodes: int = 10
    """Noise-free episodes of the final unperturbed policy at the end of the run, reported as
    ``theta_eval`` in summary.json; their env steps are not counted in the budget."""
    episodes: int = 1
    """Episodes per member; its fitness is their mean return (both members of a mirrored pair
    play the same ones). Less noise per generation, for as many env steps as that many times the
    members."""
    evaluator: Literal["serial", "process", "ray"] = "serial"
    """Where members are evaluated with host envs: this process, local worker processes or Ray
    actors (with backend 'jax' the whole population is one batch of envs inside XLA)."""
    num_workers: int = 2
    """Worker processes / Ray actors (process and ray evaluators)."""
    ray_address: str | None = None
    """Ray cluster to join ('auto' for the local cluster's head); None starts a local Ray."""

    def __post_init__(self):
        check_fields(self, at_least_one=("population", "episodes", "num_workers",
                                         "final_eval_episodes"),
                     positive=("sigma", "learning_rate", "obs_clip", "obs_min_var"),
                     non_negative=("l2_coef", "action_noise"), unit=("obs_norm_prob",))
        if self.population % 2:
            raise ScnError(f"ESConfig.population must be even (mirrored pairs), got "
                           f"{self.population}")
        if self.evaluator not in ("serial", "process", "ray"):
            raise ScnError(f"ESConfig.evaluator must be serial, process or ray, got "
                           f"{self.evaluator!r} (JAX-native envs: backend 'jax')")


def make_evaluator(run: RunSpec, cfg: ESConfig):
    """The population evaluator of the run: XLA for ``backend="jax"``, else ``cfg.evaluator``."""
    from scn.trainers import evaluators

    if run.backend == "jax":
        from scn.envs import is_jax_env, jax_env_ids
        from scn.trainers.jax_collector import JaxEvaluator

        if not is_jax_env(run.env_id):
            raise ScnError(f"backend 'jax' needs a JAX-native env ({', '.join(jax_env_ids())}); "
                           f"{run.env_id} runs with backend gymnasium")
        if cfg.evaluator != "serial":
            raise ScnError(f"ESConfig.evaluator {cfg.evaluator!r} evaluates host envs; with "
                           "backend 'jax' the population is evaluated inside XLA")
        return JaxEvaluator(run.env_id, run.policy)
    if cfg.evaluator == "serial":
        return evaluators.SerialEvaluator(run.env_id, run.policy)
    if cfg.evaluator == "process":
        return evaluators.ProcessEvaluator(run.env_id, run.policy, cfg.num_workers)
    from scn.trainers.ray_evaluator import RayEvaluator

    return RayEvaluator(run.env_id, run.policy, cfg.num_workers, cfg.ray_address)


def merge_obs_stats(stats: RunningMeanStd, res) -> RunningMeanStd:
    """Add the recorded members' observations, in member order (the same on every backend)."""
    for count, s, sq in zip(res.obs_count, res.obs_sum, res.obs_sumsq, strict=True):
        if count > 0:
            mean = s / count
            stats = stats.merge(RunningMeanStd(mean, np.maximum(sq / count - mean * mean, 0.0),
                                               float(count)))
    return stats


class ESLearner:
    """ES's side of the trainer contract: one generation per iteration.

    The budget counts the population's env steps; the unperturbed policy's probe episode each
    generation (``theta_return``) and the final evaluation are logged and not counted.
    """

    def __init__(self, run: RunSpec, cfg: ESConfig, evaluator=None):
        """``evaluator``: one to share (``ESSeeds``'), closed by its owner; by default the
        learner makes (and closes) its own."""
        self.run, self.cfg = run, cfg
        self.total_timesteps = run.total_timesteps
        self.env = make_env(run.env_id)  # validates the env id; plays the probe episodes
        self._owns_evaluator = evaluator is None
        try:
            self.policy = make_policy(run.policy, "es", self.env.observation_space,
                                      self.env.action_space)
            if self.policy.spec.cnn:
                raise ScnError(f"ES evaluates populations with the numpy forward, which has no "
                               f"CNN: {self.policy.spec.name} is not available for ES")
            self.evaluator = make_evaluator(run, cfg) if evaluator is None else evaluator
        except BaseException:
            self.env.close()
            raise
        flat, self.unravel = ravel(self.policy.init(jax.random.key(run.seed)))
        self.theta = np.asarray(flat, np.float32)
        self.optimizer = optax.adam(cfg.learning_rate)
        self.opt_state = self.optimizer.init(self.theta)
        self.stats = RunningMeanStd.zeros(self.policy.obs_shape, epsilon=1e-2)
        self.rng = np.random.default_rng(run.seed)

    def done(self, iteration: int, timesteps: int) -> bool:
        return timesteps >= self.total_timesteps

    def start(self) -> None:
        pass

    def iterate(self, iteration: int) -> Iteration:
        tasks = self.plan()
        return self.update(tasks, [self.evaluator.evaluate(task) for task in tasks])

    def plan(self) -> list[Task]:
        """The generation's work, one ``Task`` per episode round (draws from the run's rng)."""
        cfg, rng, h = self.cfg, self.rng, self.cfg.population // 2
        noise_seeds = rng.integers(2**31, size=h)
        return [Task(self.theta, cfg.sigma, noise_seeds, rng.integers(2**31, size=h),
                     rng.random(cfg.population) < cfg.obs_norm_prob, self.stats.mean,
                     self.stats.var, cfg.obs_clip, cfg.obs_min_var, cfg.action_noise)
                for _ in range(cfg.episodes)]

    def update(self, tasks: list[Task], played: list) -> Iteration:
        """The ES step from the members' results (``MemberResults``) of ``plan()``'s tasks, then
        the probe episode."""
        cfg, rng, h = self.cfg, self.rng, self.cfg.population // 2
        noise_seeds = tasks[0].noise_seeds
        fitness = np.mean([res.returns for res in played], axis=0)
        noise = np.stack([perturbation(s, self.theta.size) for s in noise_seeds])
        grad = mirrored_gradient(noise, fitness[:h], fitness[h:]).astype(np.float32)
        updates, self.opt_state = self.optimizer.update(-grad + cfg.l2_coef * self.theta,
                                                        self.opt_state)
        self.theta = np.asarray(optax.apply_updates(self.theta, updates), np.float32)
        for res in played:
            self.stats = merge_obs_stats(self.stats, res)
        returns = np.concatenate([res.returns for res in played])
        lengths = np.concatenate([res.lengths for res in played])
        probe = play_episodes(self.inference_policy(), self.env, episodes=1,
                              seed=int(rng.integers(2**31)))
        steps = int(lengths.sum())
        metrics = {"pop_return_mean": float(returns.mean()), "pop_return_max": float(fitness.max()),
                   "theta_return": probe.returns[0], "theta_length": probe.lengths[0],
                   "grad_norm": float(np.linalg.norm(grad)),
                   "theta_norm": float(np.linalg.norm(self.theta))}
        return Iteration(
            steps=steps, episodes=[(steps, r, int(n)) for r, n in
                                   zip(returns, lengths, strict=True)],
            metrics=metrics,
            scalars={"charts/pop_return_mean": metrics["pop_return_mean"],
                     "eval/theta_return": metrics["theta_return"],
                     "losses/grad_norm": metrics["grad_norm"]})

    def inference_policy(self) -> InferencePolicy:
        return InferencePolicy(self.policy, self.unravel(self.theta), self.stats, self.cfg.obs_clip,
                               self.cfg.obs_min_var)

    def state_dict(self) -> dict[str, Any]:
        return {"theta": self.theta, "opt_state": serialization.to_state_dict(self.opt_state),
                "obs_norm": self.stats.to_dict(), "rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.theta = np.asarray(state["theta"], np.float32)
        self.opt_state = restore_layout(self.opt_state, state["opt_state"], "the checkpoint")
        self.stats = RunningMeanStd.from_dict(state["obs_norm"])
        self.rng.bit_generator.state = json.loads(state["rng"])

    def save_policy(self, path: Path, metadata: dict[str, Any]) -> None:
        save_policy(path, self.policy, self.unravel(self.theta), self.stats, self.cfg.obs_clip,
                    metadata=metadata, obs_min_var=self.cfg.obs_min_var)

    def summary_extra(self, iteration: int) -> dict[str, Any]:
        """Generations, and the final unperturbed policy's noise-free evaluation (reset seeds
        from the run's seed alone, so a resumed run reports the same)."""
        res = play_episodes(self.inference_policy(), self.env,
                            episodes=self.cfg.final_eval_episodes,
                            seed=FINAL_EVAL_SEED + 1000 * self.run.seed)
        return {"generations": iteration, "theta_eval": {
            "episodes": len(res.returns), "mean": float(np.mean(res.returns)),
            "std": float(np.std(res.returns)), "returns": [float(r) for r in res.returns],
            "steps": int(np.sum(res.lengths)), "counted_in_budget": False}}

    def close(self) -> None:
        try:
            if self._owns_evaluator:
                self.evaluator.close()
        finally:
            self.env.close()


class ESSeeds:
    """ES's ``MultiLearner`` for JAX-native envs: every seed's generation in one XLA program.

    One ``ESLearner`` per seed keeps its host state (theta, Adam, observation statistics, rng,
    probe env) and plans and applies its generation exactly as alone; the populations of all
    active seeds are played in one call of the shared ``JaxEvaluator`` (``evaluate_many``: vmap
    over the seeds). A seed whose budget is spent sits out (ES budgets end at different
    generations). Results equal one-by-one runs to float tolerance (tests/unit/test_seeds.py).
    """

    def __init__(self, runs: list[RunSpec], cfg: ESConfig):
        if runs[0].backend != "jax":
            raise ScnError("ES trains seeds as one program on backend 'jax' only")
        first = ESLearner(runs[0], cfg)
        self.learners = [first]
        try:
            for run in runs[1:]:
                self.learners.append(ESLearner(run, cfg, evaluator=first.evaluator))
        except BaseException:
            self.close()
            raise
        self.total_timesteps = first.total_timesteps

    def done(self, index: int, iteration: int, timesteps: int) -> bool:
        return self.learners[index].done(iteration, timesteps)

    def start(self) -> None:
        pass

    def iterate(self, iteration: int, active: list[bool]) -> list[Iteration | None]:
        live = [i for i, a in enumerate(active) if a]
        tasks = {i: self.learners[i].plan() for i in live}
        rounds = [self.learners[0].evaluator.evaluate_many([tasks[i][e] for i in live])
                  for e in range(self.learners[0].cfg.episodes)]
        out: list[Iteration | None] = [None] * len(self.learners)
        for k, i in enumerate(live):
            out[i] = self.learners[i].update(tasks[i], [played[k] for played in rounds])
        return out

    def state_dict(self, index: int) -> dict[str, Any]:
        return self.learners[index].state_dict()

    def load_state_dicts(self, states: list[dict[str, Any]]) -> None:
        for learner, state in zip(self.learners, states, strict=True):
            learner.load_state_dict(state)

    def save_policy(self, index: int, path: Path, metadata: dict[str, Any]) -> None:
        self.learners[index].save_policy(path, metadata)

    def summary_extra(self, index: int, iteration: int) -> dict[str, Any]:
        return self.learners[index].summary_extra(iteration)

    def close(self) -> None:
        for learner in reversed(self.learners):  # the first, which owns the evaluator, last
            learner.close()


TRAINER = Trainer("es", ESConfig, ESLearner, backends=("gymnasium", "jax"), policy_family="es",
                  description="OpenAI-ES with the paper's sigma 0.1 and learning rate 0.01",
                  counter="generation", make_multi_learner=ESSeeds)
