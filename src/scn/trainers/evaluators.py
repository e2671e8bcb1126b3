"""ES population evaluators behind one interface: ``serial``, ``process`` (and Ray, see es.py).

A generation's work is a ``Task``: the current parameter vector, sigma, one noise seed and one
episode seed per mirrored pair, which members record observation statistics, the frozen
observation normaliser and the std of the Gaussian action noise of training rollouts
(es-starter's MuJoCo configurations: 0.01; each member draws it from its own stream, seeded by
its episode seed and member index). Evaluators regenerate every perturbation from its seed, so no
perturbation or perturbed parameter vector is ever shipped. Members are numbered
``0..h-1`` for ``theta + sigma eps_i`` and ``h..2h-1`` for ``theta - sigma eps_i``; a pair shares
its episode seed (common random numbers).

``MemberRunner`` evaluates any subset of the members: one Gymnasium env per member, all stepped
together, with one batched numpy policy call per step. A member's computation does not depend on
which other members share its runner, so every backend returns the same numbers bit for bit.
``member_thetas`` (the members' parameter vectors) and ``ObsNormalizer`` (the frozen observation
normaliser) are shared with the XLA evaluator (``scn.trainers.jax_collector.JaxEvaluator``), so
both play the same members on the same inputs.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from scn.envs import make_env
from scn.errors import ScnError
from scn.policies import FlatLayout, make_policy, numpy_forward
from scn.running_stats import floored_stddev, standardize


@dataclass(frozen=True)
class Task:
    """One generation of ES work (see the module docstring)."""

    theta: np.ndarray  # [n] float32
    sigma: float
    noise_seeds: np.ndarray  # [h]
    episode_seeds: np.ndarray  # [h]
    record_obs: np.ndarray  # [2h] bool
    obs_mean: np.ndarray  # [obs]
    obs_var: np.ndarray  # [obs]
    obs_clip: float
    obs_min_var: float = 1e-2  # the normaliser's variance floor (es-starter's)
    action_noise: float = 0.0  # std of the Gaussian noise on continuous actions

    @property
    def population(self) -> int:
        return 2 * len(self.noise_seeds)


def perturbation(seed: int, n: int) -> np.ndarray:
    """The standard-normal perturbation ``eps`` of a noise seed, ``[n]`` float32."""
    return np.random.default_rng(int(seed)).standard_normal(n, dtype=np.float32)


def member_thetas(task: Task, members: np.ndarray) -> np.ndarray:
    """The parameter vectors ``[M, n]`` float32 of ``members`` (``theta +- sigma eps``).

    Each pair's perturbation is drawn once, and a member's vector is computed alone, so it does
    not depend on which other members are asked for.
    """
    h = len(task.noise_seeds)
    pairs = members % h
    signs = np.where(members < h, 1.0, -1.0).astype(np.float32)
    noise = {int(p): perturbation(task.noise_seeds[p], task.theta.size) for p in np.unique(pairs)}
    return np.stack([task.theta + s * np.float32(task.sigma) * noise[int(p)]
                     for p, s in zip(pairs, signs, strict=True)])


class ObsNormalizer(NamedTuple):
    """A generation's frozen observation normaliser, ``clip((obs - mean) / sqrt(max(var,
    min_var)))`` (es-starter's std floor, ``scn.running_stats.floored_stddev``).

    Frozen, because every member of a generation must see the same normalisation for their
    returns to be comparable; the statistics are updated between generations. Works on numpy and
    jax arrays (``scn.running_stats``); ``of`` takes the square root once, where it is built.
    """

    mean: Any
    std: Any
    clip: Any

    @staticmethod
    def of(mean, var, clip, min_var) -> ObsNormalizer:
        return ObsNormalizer(mean, floored_stddev(var, min_var), clip)

    @staticmethod
    def of_task(task: Task) -> ObsNormalizer:
        return ObsNormalizer.of(task.obs_mean, task.obs_var, task.obs_clip, task.obs_min_var)

    def __call__(self, obs):
        return standardize(obs, self.mean, self.std, self.clip)


def action_noise_streams(task: Task, members: np.ndarray) -> list[np.random.Generator]:
    """One generator per member for its action noise, seeded by (episode seed, member): a
    member's noise does not depend on which runner plays it."""
    h = len(task.noise_seeds)
    return [np.random.default_rng([int(task.episode_seeds[m % h]), int(m)]) for m in members]


@dataclass
class MemberResults:
    """Per-member results, ``[M]`` (``[M, obs]`` for the observation sums)."""

    members: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    obs_count: np.ndarray
    obs_sum: np.ndarray
    obs_sumsq: np.ndarray

    @staticmethod
    def concat(parts: list[MemberResults]) -> MemberResults:
        """Join parts and sort by member index."""
        cat = {k: np.concatenate([getattr(p, k) for p in parts])
               for k in MemberResults.__annotations__}
        order = np.argsort(cat["members"], kind="stable")
        return MemberResults(**{k: v[order] for k, v in cat.items()})


class MemberRunner:
    """Evaluates a subset of a generation's members in one process (see the module docstring)."""

    def __init__(self, env_id: str, policy_spec: str):
        self.env_id = env_id
        self.envs = [make_env(env_id)]
        self.policy = make_policy(policy_spec, "es", self.envs[0].observation_space,
                                  self.envs[0].action_space)
        self._flat = FlatLayout(self.policy)
        self.num_params = self._flat.size
        self.dt = float(getattr(self.envs[0].unwrapped, "dt", 1.0))

    def _stacked_params(self, thetas: np.ndarray):
        """Flat ``[P, n]`` vectors -> a params tree with a leading ``P`` axis (views, no copy)."""
        return self._flat.stacked(thetas)

    def run(self, task: Task, members: np.ndarray) -> MemberResults:
        h, P = len(task.noise_seeds), len(members)
        while len(self.envs) < P:
            self.envs.append(make_env(self.env_id))
        pairs = members % h
        thetas = member_thetas(task, members)
        rows = np.arange(P)  # members in the batched policy call
        forward = numpy_forward(self.policy, self._stacked_params(thetas), stacked=True)
        obs = np.stack([self.envs[j].reset(seed=int(task.episode_seeds[p]))[0]
                        for j, p in enumerate(pairs)]).astype(np.float64)
        obs_dim = obs.shape[1:]
        record = task.record_obs[members]
        count = np.zeros(P)
        obs_sum, obs_sumsq = np.zeros((P, *obs_dim)), np.zeros((P, *obs_dim))
        returns, lengths = np.zeros(P), np.zeros(P, np.int64)
        active = np.ones(P, bool)
        normalize = ObsNormalizer.of_task(task)
        noisy = task.action_noise > 0 and self.policy.action.kind != "discrete"
        streams = action_noise_streams(task, members) if noisy else []
        while active.any():
            live = np.flatnonzero(active)
            if len(live) <= len(rows) // 2:  # drop finished members from the batched call
                rows = live
                forward = numpy_forward(self.policy, self._stacked_params(thetas[rows]),
                                        stacked=True)
            count += record & active
            obs_sum += obs * (record & active)[:, None]
            obs_sumsq += obs * obs * (record & active)[:, None]
            obs_n = normalize(obs[rows])
            out = forward(obs_n.astype(np.float32), (lengths[rows] * self.dt).astype(np.float32))
            if noisy:
                out = out + task.action_noise * np.stack(
                    [streams[j].standard_normal(out.shape[1:]) for j in rows]).astype(np.float32)
            actions = dict(zip(rows.tolist(), self.policy.postprocess(out, np), strict=True))
            for j in live:
                o, r, terminated, truncated, _ = self.envs[j].step(actions[j])
                returns[j] += r
                lengths[j] += 1
                obs[j] = o
                if terminated or truncated:
                    active[j] = False
        return MemberResults(members, returns, lengths, count, obs_sum, obs_sumsq)

    def close(self) -> None:
        for env in self.envs:
            env.close()


class Evaluator(ABC):
    """Evaluates every member of a generation; results come back in member order."""

    @abstractmethod
    def evaluate(self, task: Task) -> MemberResults: ...

    @abstractmethod
    def close(self) -> None: ...


class SerialEvaluator(Evaluator):
    """The whole population in this process: one vector of envs, one policy call per step."""

    def __init__(self, env_id: str, policy_spec: str):
        self.runner = MemberRunner(env_id, policy_spec)

    def evaluate(self, task: Task) -> MemberResults:
        return self.runner.run(task, np.arange(task.population))

    def close(self) -> None:
        self.runner.close()


def split_members(population: int, parts: int) -> list[np.ndarray]:
    """Members by pair, in ``parts`` contiguous chunks (a pair stays together: one noise draw)."""
    h = population // 2
    return [np.concatenate([c, c + h]) for c in np.array_split(np.arange(h), parts) if len(c)]


def _worker(conn, env_id: str, policy_spec: str) -> None:
    runner = MemberRunner(env_id, policy_spec)
    conn.send("ready")
    while True:
        msg = conn.recv()
        if msg is None:
            break
        task, members = msg
        conn.send(runner.run(task, members))
    runner.close()


class ProcessEvaluator(Evaluator):
    """Local worker processes (spawned), each with its own envs; pairs split evenly among them."""

    def __init__(self, env_id: str, policy_spec: str, num_workers: int):
        if num_workers < 1:
            raise ScnError(f"--es.num-workers must be at least 1, got {num_workers}")
        ctx = mp.get_context("spawn")
        self.conns, self.procs = [], []
        for _ in range(num_workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, env_id, policy_spec), daemon=True)
            proc.start()
            self.conns.append(parent)
            self.procs.append(proc)
        for conn in self.conns:
            try:
                conn.recv()
            except EOFError as e:
                self.close()
                raise ScnError("an ES worker process failed to start (its error is above)") from e

    def evaluate(self, task: Task) -> MemberResults:
        chunks = split_members(task.population, len(self.conns))
        try:
            for conn, members in zip(self.conns, chunks, strict=False):
                conn.send((task, members))
            return MemberResults.concat([conn.recv() for conn, _ in
                                         zip(self.conns, chunks, strict=False)])
        except (EOFError, BrokenPipeError) as e:
            raise ScnError("an ES worker process died; the process evaluator does not "
                           "reschedule work (the ray evaluator does): resume the run") from e

    def close(self) -> None:
        for conn in self.conns:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(None)
        for proc in self.procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
