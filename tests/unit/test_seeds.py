"""Several seeds of one cell as one program (``train_seeds``): each seed's run directory equals
the one ``train`` writes for that seed alone.

ES: bit for bit (progress rows but for sps / wall time, episodes.csv, summary, policy). PPO:
episodes.csv bit for bit, the update's metrics and the policy parameters to float tolerance
(rtol 1e-4): XLA compiles the vmapped update differently (the reductions' order), which moves
the last bits. A group killed after a checkpoint resumes; a group checkpoint loads into a
single-seed learner. The lifecycle (logs, fallbacks, refusals) is tested on a trainer that needs
no env.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from scn.errors import ScnError
from scn.policies import load_policy, ravel
from scn.rundir import read_checkpoint
from scn.trainers import RunSpec, train, train_seeds
from scn.trainers.base import Iteration, Trainer, register, unregister
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig, PPOLearner

SEEDS = (1, 2)
PPO = PPOConfig(num_envs=8, num_steps=16, num_minibatches=2, update_epochs=2, learning_rate=2e-3)
ES = ESConfig(population=8, final_eval_episodes=2)
VOLATILE = ("sps", "wall_s")


def _runs(budget: int) -> list[RunSpec]:
    return [RunSpec("scn/Merge-v1", "scn-16", s, budget, backend="jax", checkpoint_every=2)
            for s in SEEDS]


def _progress(run_dir) -> list[dict[str, str]]:
    with open(run_dir / "progress.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in VOLATILE} for row in csv.DictReader(f)]


def _summary(run_dir) -> dict:
    doc = json.loads((run_dir / "summary.json").read_text())
    return {k: v for k, v in doc.items() if k not in ("wall_time_s", "steps_per_second")}


def _params(run_dir) -> np.ndarray:
    return np.asarray(ravel(load_policy(run_dir / "policy.scn").params)[0])


def _close(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b) and [list(r) for r in a] == [list(r) for r in b]
    for x, y in zip(a, b, strict=True):
        for k in x:
            if x[k] != y[k]:
                np.testing.assert_allclose(float(x[k]), float(y[k]), rtol=1e-4, atol=1e-6,
                                           err_msg=k)


class StopError(Exception):
    pass


def _stop_after(iterations: int):
    seen = []

    def progress(info):
        seen.append(info)
        if len(seen) == iterations:
            raise StopError

    return progress


def test_ppo_seeds_as_one_program_killed_and_resumed_equal_seeds_one_by_one(tmp_path):
    runs = _runs(PPO.batch_size * 4)
    outs = [tmp_path / f"group-{r.seed}" for r in runs]
    with pytest.raises(StopError):  # killed in iteration 3, after the checkpoints of iteration 2
        train_seeds(runs, PPO, outs, progress=_stop_after(3))
    assert not any((out / "summary.json").exists() for out in outs)
    # a group checkpoint has the single-seed layout: seed 2's loads into its own learner
    state = read_checkpoint(outs[1] / "checkpoints" / "latest.ckpt")["state"]
    alone = PPOLearner(runs[1], PPO)
    alone.load_state_dict(state)
    alone.close()
    train_seeds(runs, PPO, outs, resume=True)
    for r in runs:
        train(r, PPO, tmp_path / f"alone-{r.seed}")
    for s in SEEDS:
        group, alone = tmp_path / f"group-{s}", tmp_path / f"alone-{s}"
        assert (group / "episodes.csv").read_text() == (alone / "episodes.csv").read_text()
        _close(_progress(group), _progress(alone))
        np.testing.assert_allclose(_params(group), _params(alone), rtol=1e-4, atol=1e-6)
        assert sorted(p.name for p in (group / "checkpoints").iterdir()) == sorted(
            p.name for p in (alone / "checkpoints").iterdir())
    # the seeds really differ from each other
    assert (tmp_path / "group-1" / "episodes.csv").read_text() != (
        tmp_path / "group-2" / "episodes.csv").read_text()


def test_es_seeds_as_one_program_equal_seeds_one_by_one_bit_for_bit(tmp_path):
    runs = _runs(6000)  # ES budgets end at different generations per seed
    train_seeds(runs, ES, [tmp_path / f"group-{r.seed}" for r in runs])
    for r in runs:
        train(r, ES, tmp_path / f"alone-{r.seed}")
    lengths = set()
    for s in SEEDS:
        group, alone = tmp_path / f"group-{s}", tmp_path / f"alone-{s}"
        assert _progress(group) == _progress(alone)
        lengths.add(len(_progress(group)))
        assert (group / "episodes.csv").read_text() == (alone / "episodes.csv").read_text()
        assert _summary(group) == _summary(alone)
        np.testing.assert_array_equal(_params(group), _params(alone))
    assert len(lengths) > 1  # one seed ran more generations than the other


# -- the lifecycle alone, with a trainer that needs no env ----------------------------------------
@dataclass(frozen=True)
class CountConfig:
    steps: int = 4
    """Env steps per iteration."""


class CountLearner:
    """Iteration i of seed s yields one episode of return 100 s + i."""

    def __init__(self, run, cfg):
        self.seed, self.total_timesteps, self.steps, self.n = run.seed, run.total_timesteps, \
            cfg.steps, 0

    def done(self, iteration, timesteps):
        return timesteps >= self.total_timesteps

    def start(self):
        pass

    def iterate(self, iteration):
        self.n += 1
        return Iteration(self.steps, [(self.steps, 100.0 * self.seed + iteration, self.steps)],
                         {"n": float(self.n)}, {})

    def state_dict(self):
        return {"n": self.n}

    def load_state_dict(self, state):
        self.n = int(state["n"])

    def save_policy(self, path: Path, metadata):
        path.write_text(json.dumps({**metadata, "n": self.n}))

    def summary_extra(self, iteration):
        return {"n": self.n}

    def close(self):
        pass


BUILT: list[list[int]] = []  # the seeds of every CountSeeds built


class CountSeeds:
    def __init__(self, runs, cfg):
        self.learners = [CountLearner(r, cfg) for r in runs]
        self.total_timesteps = runs[0].total_timesteps
        BUILT.append([r.seed for r in runs])

    def done(self, i, iteration, timesteps):
        return self.learners[i].done(iteration, timesteps)

    def start(self):
        pass

    def iterate(self, iteration, active):
        return [lr.iterate(iteration) if a else None
                for lr, a in zip(self.learners, active, strict=True)]

    def state_dict(self, i):
        return self.learners[i].state_dict()

    def load_state_dicts(self, states):
        for lr, st in zip(self.learners, states, strict=True):
            lr.load_state_dict(st)

    def save_policy(self, i, path, metadata):
        self.learners[i].save_policy(path, metadata)

    def summary_extra(self, i, iteration):
        return self.learners[i].summary_extra(iteration)

    def close(self):
        pass


@pytest.fixture
def count_trainer():
    t = register(Trainer("count", CountConfig, CountLearner, backends=("jax",),
                         policy_family="ppo", make_multi_learner=CountSeeds))
    BUILT.clear()
    yield t
    unregister("count")


def _count_runs(budget=16):
    return [RunSpec("Count-v0", "mlp-4", s, budget, backend="jax", checkpoint_every=2)
            for s in (1, 2, 3)]


def test_a_group_writes_what_each_seed_alone_writes(tmp_path, count_trainer):
    runs, cfg = _count_runs(), CountConfig()
    summaries = train_seeds(runs, cfg, [tmp_path / f"g{r.seed}" for r in runs])
    assert BUILT == [[1, 2, 3]] and [s.seed for s in summaries] == [1, 2, 3]
    for r in runs:
        train(r, cfg, tmp_path / f"a{r.seed}")
        g, a = tmp_path / f"g{r.seed}", tmp_path / f"a{r.seed}"
        assert _progress(g) == _progress(a) and _summary(g) == _summary(a)
        assert (g / "episodes.csv").read_text() == (a / "episodes.csv").read_text()
        assert (g / "policy.scn").read_text() == (a / "policy.scn").read_text()


def test_resumed_seeds_at_different_iterations_run_one_by_one(tmp_path, count_trainer):
    runs, cfg = _count_runs(), CountConfig()
    outs = [tmp_path / f"g{r.seed}" for r in runs]
    with pytest.raises(StopError):
        train_seeds(runs, cfg, outs, progress=_stop_after(3))  # checkpoints at iteration 2
    train(runs[0], cfg, outs[0], resume=True)  # seed 1 finishes alone
    train_seeds(runs, cfg, outs, resume=True)  # seed 1 finished, 2 and 3 at 2: one by one
    assert BUILT == [[1, 2, 3], [1, 2, 3]]  # built (validation), not iterated
    for r in runs:
        train(r, cfg, tmp_path / f"a{r.seed}")
        assert _progress(outs[r.seed - 1]) == _progress(tmp_path / f"a{r.seed}")
    # resumed together from the same iteration: one group
    outs = [tmp_path / f"h{r.seed}" for r in runs]
    with pytest.raises(StopError):
        train_seeds(runs, cfg, outs, progress=_stop_after(3))
    train_seeds(runs, cfg, outs, resume=True)
    for r in runs:
        assert _progress(outs[r.seed - 1]) == _progress(tmp_path / f"a{r.seed}")


def test_bad_groups_are_refused_before_anything_is_written(tmp_path, count_trainer):
    runs, cfg = _count_runs(), CountConfig()
    other = RunSpec("Count-v0", "mlp-8", 4, 16, backend="jax")
    with pytest.raises(ScnError, match="differ in their"):
        train_seeds([*runs[:2], other], cfg, [tmp_path / str(i) for i in range(3)])
    with pytest.raises(ScnError, match="as many run directories"):
        train_seeds(runs, cfg, [tmp_path / "a"])
    with pytest.raises(ScnError, match="differ in their"):
        train_seeds([runs[0], runs[0]], cfg, [tmp_path / "a", tmp_path / "b"])
    assert not any(tmp_path.iterdir())
