"""The trainer contract: a trainer added in one module with one registry entry appears in
``scn train --algo``, ``scn sweep`` and the experiment sets, and runs through the shared lifecycle
(run directory, checkpoints, resume, summary)."""

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from scn.cli import main
from scn.envs import make_env
from scn.errors import ScnError
from scn.policies import InferencePolicy, make_policy, ravel, save_policy
from scn.rundir import read_episodes, read_summary
from scn.trainers import RunSpec, Trainer, register, train, trainers
from scn.trainers.base import Iteration, unregister
from scn.trainers.rollout import play_episodes


# -- the one module: a random-search trainer ----------------------------------------------------
@dataclass(frozen=True)
class SearchConfig:
    """Random search: perturb the parameters, keep the perturbation if its episode scores more."""

    step_size: float = 0.1
    """Std of the parameter perturbation."""

    def __post_init__(self):
        if not self.step_size > 0:
            raise ScnError(f"SearchConfig.step_size must be positive, got {self.step_size}")


class SearchLearner:
    def __init__(self, run: RunSpec, cfg: SearchConfig):
        self.env = make_env(run.env_id)
        self.policy = make_policy(run.policy, "es", self.env.observation_space,
                                  self.env.action_space)
        import jax

        flat, self.unravel = ravel(self.policy.init(jax.random.key(run.seed)))
        self.theta = np.asarray(flat, np.float32)
        self.best = -np.inf
        self.rng = np.random.default_rng(run.seed)
        self.cfg, self.total_timesteps = cfg, run.total_timesteps

    def done(self, iteration: int, timesteps: int) -> bool:
        return timesteps >= self.total_timesteps

    def start(self) -> None:
        pass

    def iterate(self, iteration: int) -> Iteration:
        trial = self.theta + self.cfg.step_size * self.rng.standard_normal(self.theta.size)
        res = play_episodes(InferencePolicy(self.policy, self.unravel(trial.astype(np.float32))),
                            self.env, episodes=1, seed=int(self.rng.integers(2**31)))
        if res.returns[0] > self.best:
            self.theta, self.best = trial.astype(np.float32), res.returns[0]
        steps = res.lengths[0]
        return Iteration(steps, [(steps, res.returns[0], steps)], {"best": float(self.best)},
                         {"charts/best": float(self.best)})

    def state_dict(self) -> dict[str, Any]:
        return {"theta": self.theta, "best": float(self.best),
                "rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.theta, self.best = np.asarray(state["theta"], np.float32), float(state["best"])
        self.rng.bit_generator.state = json.loads(state["rng"])

    def save_policy(self, path: Path, metadata: dict[str, Any]) -> None:
        save_policy(path, self.policy, self.unravel(self.theta), metadata=metadata)

    def summary_extra(self, iteration: int) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self.env.close()


# -- the one registry entry -----------------------------------------------------------------------
@pytest.fixture
def search():
    register(Trainer("search", SearchConfig, SearchLearner, backends=("gymnasium",),
                     policy_family="es", description="random search (a test trainer)"))
    yield "search"
    unregister("search")


ENV = "Pendulum-v1"  # 200-step episodes


def test_registered_trainer_trains_through_the_lifecycle(search, tmp_path):
    run = RunSpec(ENV, "linear", 3, 1000, checkpoint_every=2)
    s = train(run, SearchConfig(step_size=0.5), tmp_path / "a")
    assert (s.algo, s.timesteps, s.episodes) == ("search", 1000, 5)
    steps, returns = read_episodes(tmp_path / "a")
    assert steps.tolist() == [200, 400, 600, 800, 1000] and s.final_reward == returns.mean()
    config = json.loads((tmp_path / "a/config.json").read_text())
    assert config["algo"] == "search" and config["search"] == {"step_size": 0.5}
    header = (tmp_path / "a/progress.csv").read_text().splitlines()[0]
    assert header == "iteration,timesteps,episodes,ep_return_mean,best,sps,wall_s"
    # a finished run is returned as it is; the same seed gives the same run
    assert train(run, SearchConfig(step_size=0.5), tmp_path / "a", resume=True) == s
    again = train(run, SearchConfig(step_size=0.5), tmp_path / "b")
    assert again.final_reward == s.final_reward
    assert (tmp_path / "a/policy.scn").read_bytes() == (tmp_path / "b/policy.scn").read_bytes()


def test_interrupted_run_resumes_exactly(search, tmp_path):
    run = RunSpec(ENV, "linear", 4, 1200, checkpoint_every=2)
    full = train(run, SearchConfig(), tmp_path / "full")

    def stop(info):
        if info.timesteps >= 600:  # one iteration after the checkpoint at 400 steps
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(run, SearchConfig(), tmp_path / "cut", progress=stop)
    resumed = train(run, SearchConfig(), tmp_path / "cut", resume=True)
    assert (resumed.episodes, resumed.final_reward) == (full.episodes, full.final_reward)
    for name in ("episodes.csv", "policy.scn"):
        assert (tmp_path / "cut" / name).read_bytes() == (tmp_path / "full" / name).read_bytes()


def test_registry_rules(search):
    assert list(trainers())[:4] == ["ppo", "es", "acktr", "search"]
    with pytest.raises(ScnError, match="supports the backends gymnasium, not 'jax'"):
        train(RunSpec("scn/Merge-v1", "linear", 1, 100, "jax"), SearchConfig(), "/nonexistent")
    with pytest.raises(ScnError, match="already belongs to 'search'"):
        register(Trainer("other", SearchConfig, SearchLearner, ("gymnasium",), "es"))


def test_registered_trainer_in_scn_train(search, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    help_text = capsys.readouterr().out
    assert "search" in help_text and "--search.step-size" in help_text
    out = tmp_path / "run"
    main(["train", "--algo", "search", "--env", ENV, "--policy", "linear", "--seed", "1",
          "--total-timesteps", "400", "--search.step-size", "0.3", "--out", str(out),
          "--no-progress"])
    assert read_summary(out)["timesteps"] == 400
    with pytest.raises(SystemExit) as err:
        main(["train", "--algo", "search", "--env", ENV, "--ppo.learning-rate", "1", "--out",
              str(tmp_path / "refused")])
    assert err.value.code == 2 and not (tmp_path / "refused").exists()
    assert "--ppo.learning-rate set ppo settings, but --algo search" in capsys.readouterr().err


def test_registered_trainer_in_sweeps_and_experiment_sets(search, tmp_path, capsys):
    out = tmp_path / "sweep"
    main(["sweep", "--envs", ENV, "--algos", "search", "--policies", "linear", "--seeds", "1",
          "2", "--budget", "400", "--executor", "inline", "--search.step-size", "0.2",
          "--out", str(out)])
    for seed in (1, 2):
        assert read_summary(out / f"{ENV}/search/linear/seed-{seed}")["timesteps"] == 400
    capsys.readouterr()
    main(["experiment", "run", "scn-vs-mlp", "--algos", "search", "--envs", ENV, "--seeds", "1",
          "--budget", "400", "--dry-run", "--json"])
    plan = json.loads(capsys.readouterr().out)
    assert {(r["algo"], r["policy"]) for r in plan["runs"]} == {("search", "scn-16"),
                                                                 ("search", "mlp-64")}
    assert all(r["config"] == {"step_size": 0.1} for r in plan["runs"])
