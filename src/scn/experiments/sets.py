"""The paper's experiment sets as typed Python: each a function of its options returning a Sweep.

The paper (Section 5) runs seven sets; here they are ``scn-vs-mlp`` (sets 1 and 5),
``robustness`` (2), ``ablation`` (3), ``learned-structure`` (4), ``driving`` (6), ``atari`` (7)
and ``locomotor`` (the Locomotor Net case study, Section 6). Defaults are the paper's: 2M env
steps per run and seeds 1..5 (Atari: 10M steps, seeds 0..2), each trainer's defaults (Baselines
ppo2 for PPO, the paper's sigma and learning rate for ES) unless a set says otherwise; on an env
whose family has defaults of its own for the trainer (PPO on an Atari game) a run starts from
those in every set, as ``scn train`` does (``scn.trainers.base.base_config``).

Cells are ordered seed-major (every policy and env of seed 1 first), so a sweep stopped early
already holds complete comparisons for its first seeds.

``EXPERIMENTS`` maps each name to an ``ExperimentSet``; ``ExperimentSet.sweep(**options)`` builds
the grid, rejecting options the set does not take. Nothing here touches an env: call
``check_envs`` before running a sweep.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from scn.envs.atari import GAMES, game_id
from scn.errors import ScnError
from scn.experiments.sweep import Cell, Evaluation, Sweep, with_overrides
from scn.policies.specs import parse_spec
from scn.trainers import get_trainer, trainers
from scn.trainers.base import base_config
from scn.trainers.es import ESConfig
from scn.trainers.ppo import PPOConfig

PAPER_BUDGET = 2_000_000
PAPER_SEEDS: tuple[int, ...] = (1, 2, 3, 4, 5)
# Table 1's six MuJoCo tasks, as Gymnasium v5 ids
MUJOCO_ENVS: tuple[str, ...] = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5",
                                "Humanoid-v5", "Swimmer-v5")
# Table 1's six Roboschool v1 tasks, on PyBullet (scn.envs.pybullet; the Atlas model comes from
# scn assets fetch roboschool)
ROBOSCHOOL_ENVS: tuple[str, ...] = ("HalfCheetahBulletEnv-v0", "HopperBulletEnv-v0",
                                    "Walker2DBulletEnv-v0", "AntBulletEnv-v0",
                                    "HumanoidBulletEnv-v0", "scn/AtlasForwardWalkBulletEnv-v0")
# Table 1's 12 rows
PAPER_ENVS: tuple[str, ...] = MUJOCO_ENVS + ROBOSCHOOL_ENVS
ENV_GROUPS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"mujoco": MUJOCO_ENVS, "roboschool": ROBOSCHOOL_ENVS, "paper": PAPER_ENVS})
"""Names ``--envs`` accepts for groups of env ids (``--envs roboschool``)."""
# the legged ones, for the Locomotor Net case study (Figure 10)
LOCOMOTION_ENVS: tuple[str, ...] = ("HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5",
                                    "Humanoid-v5")
DRIVING_ENVS: tuple[str, ...] = ("scn/UnprotectedLeftTurn-v1", "scn/Merge-v1")
# PPO on the driving envs (the paper gives no settings): 256 envs stepped inside XLA, 32 steps each,
# 4 minibatches x 4 epochs with a learning rate of 2e-3 (ppo2: 3e-4). These solved both v0 scenarios
# with SCN-16 and MLP-64 on seeds 1-3 (docs/results/driving.md; on the v1 left turn, whose traffic
# needs waiting for a gap, PPO mostly waits out the limit, and the changes tried on seeds >= 100 did
# not fix that, so they stay) at 4x the speed of the settings before them (64 envs x 128 steps, 16
# minibatches x 10 epochs, 3e-4; docs/benchmarks.md); with 3e-4, 4 x 4 epochs fall short on the left
# turn (seeds 1, 2: SCN-16 53 / 31). An entropy bonus of 0.03 keeps the Gaussian from settling on
# "brake" at the left-turn stop line (where every braking action looks the same, so nothing pulls
# the mean back): with the settings before, left-turn evaluations (seed 1, SCN-16 / MLP-64) 62 / 10
# without it, 56 / 93 with 0.03, 77 / 40 with 0.1.
DRIVING_PPO = PPOConfig(num_envs=256, num_steps=32, num_minibatches=4, update_epochs=4,
                        learning_rate=2e-3, ent_coef=0.03)
# ES on the driving envs: the paper's sigma and learning rate, inside XLA, and 120 members (60
# pairs) per generation: every member plays one episode of random traffic, so the fitness is
# noisy. Seed-2 evaluations with 60 / 120 members: merge SCN-16 9 / 134, left turn SCN-16
# 47 / 71, MLP-64 37 / 50 (30 members: merge -48). Observation statistics from 1% of the
# rollouts, the default when these settings were chosen and the driving results were measured
# (the MuJoCo default became every rollout later; untried on driving).
DRIVING_ES = ESConfig(population=120, obs_norm_prob=0.01)
# the paper's Table 3: the 60 games Gym listed early in 2018, Baselines' NoFrameskip-v4 ids
ATARI_ENVS: tuple[str, ...] = tuple(game_id(g) for g in GAMES)
# SCN-8 vs Baselines' CnnPolicy (MLP-512), and the ablation MLP-8, all on the Nature-CNN trunk
ATARI_POLICIES: tuple[str, ...] = ("cnn-scn-8", "cnn-mlp-512", "cnn-mlp-8")
ATARI_BUDGET = 10_000_000
ATARI_SEEDS: tuple[int, ...] = (0, 1, 2)
PAPER_SIZES: tuple[int, ...] = (64, 32, 16, 8, 4)
# Test-time noise stds (the paper does not list its levels); std 0 is the noise-free point.
NOISE_LEVELS: tuple[float, ...] = (0.0, 0.1, 0.2, 0.5, 1.0)
EVAL_EPISODES = 10

# PPO in the paper's MuJoCo and Roboschool sets: ppo2 as the paper could run it (early 2018:
# constant learning rate, raw actions to the env, the running return never reset); the later
# ppo2 is one override away (--ppo.protocol baselines-2019). The driving set has its own
# settings (DRIVING_PPO). A set's settings are for the envs it was written for: on an env whose
# family has settings of its own (an Atari game: Baselines' Atari settings, ATARI_PPO in
# scn.trainers.ppo) a run starts from the family's, in every set (``grid``, ``base_config``).
PAPER_PPO = PPOConfig(protocol="baselines-2018")
PAPER_BASES: Mapping[str, Any] = MappingProxyType({"ppo": PAPER_PPO})

# ``{algo: {field: value}}``: settings that replace the set's for every run of that trainer
Overrides = Mapping[str, Mapping[str, Any]] | None


# -- shared grid building ----------------------------------------------------------------------
def check_grid_options(budget: int, seeds: Sequence[int], envs: Sequence[str],
                       algos: Sequence[str], experiment: str,
                       allowed_algos: Sequence[str] | None = None) -> None:
    """Refuse an empty or malformed grid; ``allowed_algos`` defaults to every trainer."""
    allowed_algos = tuple(trainers()) if allowed_algos is None else allowed_algos
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ScnError(f"budget must be a positive number of env steps, got {budget!r}")
    if not seeds:
        raise ScnError("empty grid: no seeds")
    bad = [s for s in seeds if not isinstance(s, int) or s < 0]
    if bad:
        raise ScnError(f"seeds must be non-negative integers, got {', '.join(map(str, bad))}")
    if not envs:
        raise ScnError("empty grid: no envs")
    if not algos:
        raise ScnError("empty grid: no algos")
    wrong = [a for a in algos if a not in allowed_algos]
    if wrong:
        raise ScnError(f"experiment {experiment!r} trains with {', '.join(allowed_algos)} only, "
                       f"got --algos {', '.join(wrong)}")


def ablation_mlp(algo: str, width: int = 16) -> str:
    """The spec of the ablation MLP of ``scn-W`` under a trainer: an ordinary MLP with exactly
    the hidden layers of SCN's nonlinear stream (``mlp-16`` = 16x16 under PPO and ACKTR,
    ``mlp1-16`` under ES, whose SCN-16 has one hidden layer)."""
    fam = get_trainer(algo).policy_family
    depth = len(parse_spec(f"scn-{width}", fam).hidden)
    bare = f"mlp-{width}"
    return bare if len(parse_spec(bare, fam).hidden) == depth else f"mlp{depth}-{width}"


def grid(algos: Sequence[str], envs: Sequence[str],
         policies: Sequence[str] | Callable[[str], Sequence[str]],
         seeds: Sequence[int], budget: int, overrides: Overrides = None,
         checkpoint_every: int = 10, bases: Mapping[str, Any] | None = None,
         backend: str = "gymnasium") -> tuple[Cell, ...]:
    """Every (seed, env, algo, policy) cell, seed-major, duplicates dropped.

    ``policies`` is one list for every trainer, or a function of the trainer's name (the
    ablation MLP differs between ES and PPO). Each cell's config is ``overrides[algo]`` applied
    to ``base_config(algo, env, bases[algo])``: the trainer's defaults for the env's family
    where it has some (PPO on an Atari game), else ``bases[algo]`` (the set's settings, written
    for the set's own envs; default ``PAPER_BASES``), else the trainer's defaults. An override
    always wins, whatever its value. Overrides for a trainer the grid does not run are refused.
    """
    policies_of = policies if callable(policies) else (lambda algo: policies)
    if not all(policies_of(algo) for algo in algos):
        raise ScnError("empty grid: no policies")
    overrides, bases = dict(overrides or {}), dict(PAPER_BASES if bases is None else bases)
    unused = sorted(set(overrides) - set(algos))
    if unused:
        raise ScnError(f"settings for {', '.join(unused)} were given, but the grid trains with "
                       f"{', '.join(algos)} only")
    configs = {(algo, env): with_overrides(base_config(algo, env, bases.get(algo)),
                                           overrides.get(algo, {}))
               for algo in algos for env in envs}
    cells = []
    for seed in seeds:
        for env in envs:
            for algo in algos:
                for policy in policies_of(algo):
                    cells.append(Cell(algo, env, policy, seed, budget, configs[(algo, env)],
                                      checkpoint_every, backend))
    return tuple(dict.fromkeys(cells))


def _unique(items: Sequence[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(items))


# -- the sets ----------------------------------------------------------------------------------
def scn_vs_mlp(budget: int = PAPER_BUDGET, seeds: Sequence[int] = PAPER_SEEDS,
               envs: Sequence[str] = PAPER_ENVS, algos: Sequence[str] = ("ppo", "es"),
               sizes: Sequence[int] = (), overrides: Overrides = None,
               checkpoint_every: int = 10) -> Sweep:
    """SCN-16 vs MLP-64 with ES and PPO on MuJoCo and Roboschool (paper sets 1 and 5).

    Reproduces Figures 4 (ES) and 5 (PPO), the learning curves of SCN-16 and MLP-64, and the
    average-episodic-reward improvements of Section 5.1. ``sizes`` (the paper's 64, 32, 16, 8, 4)
    adds ``scn-N`` and ``mlp-N`` for each size, for Table 1: the best SCN against the best MLP
    per env (the paper's size sweep is PPO's, two hidden layers; under ES a bare ``scn-N`` has
    the paper's one hidden layer). The default envs are Table 1's 12 (``PAPER_ENVS``);
    ``envs=("mujoco",)`` or ``("roboschool",)`` picks one half (``ENV_GROUPS``).

    Preset ``quick`` (the README's main job; its wall time is in the README): PPO only, SCN-16
    vs MLP-64 on HalfCheetah-v5 and Hopper-v5, seeds 1 and 2, 250k steps per run: 8 runs, 2M
    env steps, sized to finish in minutes on a 2-core machine.
    """
    check_grid_options(budget, seeds, envs, algos, "scn-vs-mlp")
    bad = [n for n in sizes if not isinstance(n, int) or n < 1]
    if bad:
        raise ScnError(f"sizes must be positive integers, got {', '.join(map(str, bad))}")
    policies = _unique(["scn-16", "mlp-64"] + [f"{kind}-{n}" for kind in ("scn", "mlp")
                                               for n in sizes])
    cells = grid(algos, envs, policies, seeds, budget, overrides, checkpoint_every)
    return Sweep("scn-vs-mlp", cells, (), "SCN-16 vs MLP-64 (paper sets 1 and 5)")


def robustness(budget: int = PAPER_BUDGET, seeds: Sequence[int] = PAPER_SEEDS,
               envs: Sequence[str] = MUJOCO_ENVS, algos: Sequence[str] = ("ppo",),
               noise_levels: Sequence[float] = NOISE_LEVELS, episodes: int = EVAL_EPISODES,
               overrides: Overrides = None,
               checkpoint_every: int = 10) -> Sweep:
    """Test-time action and observation noise, SCN-16 vs MLP-64 (paper set 2, Figure 6).

    Trains SCN-16 and MLP-64 (PPO by default) and plays each trained policy deterministically for
    ``episodes`` episodes (the paper's 10) at each noise std: Gaussian noise added to the actions,
    or to the raw observations, at test time only. The std-0 level is one noise-free evaluation
    (``noise="none"``), the shared first point of both curves. The paper does not list its
    levels; ours are 0, 0.1, 0.2, 0.5 and 1.0.
    """
    check_grid_options(budget, seeds, envs, algos, "robustness")
    levels = tuple(float(x) for x in noise_levels)
    if not levels or any(x < 0 for x in levels):
        raise ScnError("noise_levels must list non-negative stds")
    cells = grid(algos, envs, ("scn-16", "mlp-64"), seeds, budget, overrides, checkpoint_every)
    evals = []
    for cell in cells:
        for std in levels:
            kinds = ("none",) if std == 0 else ("action", "obs")
            evals += [Evaluation("run", (cell,), "full", kind, std, episodes) for kind in kinds]
    return Sweep("robustness", cells, tuple(evals),
                 "test-time action/observation noise, SCN-16 vs MLP-64 (paper set 2)")


def ablation(budget: int = PAPER_BUDGET, seeds: Sequence[int] = PAPER_SEEDS,
             envs: Sequence[str] = PAPER_ENVS, algos: Sequence[str] = ("ppo",),
             overrides: Overrides = None, checkpoint_every: int = 10) -> Sweep:
    """SCN-16 vs its parts trained alone: Linear and the ablation MLP (paper set 3, Figure 7).

    The ablation MLP has exactly the hidden layers of SCN-16's nonlinear module
    (``ablation_mlp``): ``mlp-16``, two hidden layers of 16, under PPO (Figure 7 is PPO's) and
    ACKTR; ``mlp1-16``, one hidden layer of 16, under ES.
    """
    check_grid_options(budget, seeds, envs, algos, "ablation")
    cells = grid(algos, envs, lambda algo: ("scn-16", "linear", ablation_mlp(algo)), seeds,
                 budget, overrides, checkpoint_every)
    return Sweep("ablation", cells, (), "SCN-16 vs Linear vs MLP-16 (paper set 3)")


def learned_structure(budget: int = PAPER_BUDGET, seeds: Sequence[int] = PAPER_SEEDS,
                      envs: Sequence[str] = MUJOCO_ENVS, algos: Sequence[str] = ("ppo", "es"),
                      episodes: int = EVAL_EPISODES, overrides: Overrides = None,
                      checkpoint_every: int = 10) -> Sweep:
    """Are SCN's two streams functional controllers on their own? (paper set 4, Section 5.4).

    Trains SCN-16, Linear and the ablation MLP-16 (ES and PPO, as the paper's percentages are),
    then evaluates without noise: SCN-L (the SCN-16 run, linear stream alone) against the Linear
    run; SCN-N (the nonlinear stream alone) against the MLP-16 run; and pseudo-SCN (the trained
    Linear and MLP-16 policies summed) against the full SCN-16. The MLP is the ablation MLP of
    ``ablation`` (``mlp1-16`` under ES, whose SCN-16 stream has one layer of 16).
    """
    check_grid_options(budget, seeds, envs, algos, "learned-structure")
    cells = grid(algos, envs, lambda algo: ("scn-16", "linear", ablation_mlp(algo)), seeds,
                 budget, overrides, checkpoint_every)
    by_key = {(c.algo, c.env_id, c.seed, c.policy): c for c in cells}
    evals = []
    for c in cells:
        if c.policy != "scn-16":
            continue
        lin = by_key[(c.algo, c.env_id, c.seed, "linear")]
        mlp = by_key[(c.algo, c.env_id, c.seed, ablation_mlp(c.algo))]
        evals += [Evaluation("run", (c,), module, episodes=episodes)
                  for module in ("full", "linear", "nonlinear")]
        evals += [Evaluation("run", (lin,), episodes=episodes),
                  Evaluation("run", (mlp,), episodes=episodes),
                  Evaluation("pseudo", (lin, mlp), episodes=episodes)]
    return Sweep("learned-structure", cells, tuple(evals),
                 "SCN-L / SCN-N / pseudo-SCN against separately trained policies (paper set 4)")


def locomotor(budget: int = PAPER_BUDGET, seeds: Sequence[int] = PAPER_SEEDS,
              envs: Sequence[str] = LOCOMOTION_ENVS, algos: Sequence[str] = ("es",),
              overrides: Overrides = None, checkpoint_every: int = 10) -> Sweep:
    """Locomotor Net (``loco-16``: 16 sinusoids + linear) vs SCN-16 vs MLP-64 with ES.

    Reproduces Figure 10, the Section 6 case study, on the legged MuJoCo tasks.
    """
    check_grid_options(budget, seeds, envs, algos, "locomotor")
    cells = grid(algos, envs, ("loco-16", "scn-16", "mlp-64"), seeds, budget, overrides,
                 checkpoint_every)
    return Sweep("locomotor", cells, (), "Locomotor Net vs SCN-16 vs MLP-64 with ES (Section 6)")


def driving(budget: int = PAPER_BUDGET, seeds: Sequence[int] = PAPER_SEEDS,
            envs: Sequence[str] = DRIVING_ENVS, algos: Sequence[str] = ("es", "ppo"),
            overrides: Overrides = None, checkpoint_every: int = 10) -> Sweep:
    """SCN-16 vs MLP-64 on the urban driving scenarios with ES and PPO (paper set 6, Table 2).

    Needs our JAX-native driving envs (``scn/UnprotectedLeftTurn-v1``, ``scn/Merge-v1``), which
    every trainer steps inside XLA (backend ``jax``).
    """
    check_grid_options(budget, seeds, envs, algos, "driving")
    cells = grid(algos, envs, ("scn-16", "mlp-64"), seeds, budget, overrides, checkpoint_every,
                 bases={"ppo": DRIVING_PPO, "es": DRIVING_ES}, backend="jax")
    return Sweep("driving", cells, (), "SCN-16 vs MLP-64 on urban driving (paper set 6)")


def atari(budget: int = ATARI_BUDGET, seeds: Sequence[int] = ATARI_SEEDS,
          envs: Sequence[str] = ATARI_ENVS, algos: Sequence[str] = ("ppo",),
          policies: Sequence[str] = (), overrides: Overrides = None,
          checkpoint_every: int = 10) -> Sweep:
    """SCN-8 vs MLP-512 (and the ablation MLP-8) on Nature-CNN features, PPO (paper set 7).

    Reproduces Table 3 (games won by SCN-8 vs MLP-512 on final and on average reward) and the
    per-game learning curves (Figure 9 shows six of them) with the paper's Atari protocol: the 60
    ``NoFrameskip-v4`` games with DeepMind's preprocessing (``scn.envs.atari``), 10M steps (40M
    frames) per run, seeds 0, 1, 2, and Baselines ppo2's Atari settings (``ATARI_PPO``: 8 envs x
    128 steps, 4 minibatches x 4 epochs, lr 2.5e-4 and clip 0.1 annealed, entropy 0.01), the
    value head on the policy's own trunk. Those settings are the Atari family's, not the set's
    (``base_config``): ``scn train`` and ``scn sweep`` give a game the same. ``policies`` adds
    specs (``scn-4``: the paper's SCN-4; a spec without ``cnn-`` gets the trunk). Needs the
    ``atari`` extra (ale-py).
    """
    check_grid_options(budget, seeds, envs, algos, "atari", ("ppo",))
    extra = [p.strip().lower() for p in policies]
    extra = [p if p.startswith("cnn-") else f"cnn-{p}" for p in extra]
    for p in extra:
        parse_spec(p, "ppo")  # a malformed spec is refused before anything runs
    cells = grid(algos, envs, _unique([*ATARI_POLICIES, *extra]), seeds, budget, overrides,
                 checkpoint_every, bases={})  # PPO's Atari settings: the family's
    return Sweep("atari", cells, (), "SCN-8 vs MLP-512 on Atari with PPO (paper set 7)")


def expand_envs(envs: Sequence[str]) -> tuple[str, ...]:
    """Env ids with the group names of ``ENV_GROUPS`` (``roboschool``, ...) replaced by their ids,
    each id once, in order."""
    return _unique([e for name in envs for e in ENV_GROUPS.get(name, (name,))])


# -- the registry ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExperimentSet:
    """A named experiment set: its builder, what it reproduces, named option presets."""

    name: str
    build: Callable[..., Sweep]
    reproduces: str
    needs: str = ""
    """What the set's envs need beyond the base install, for the message when they are missing."""
    presets: Mapping[str, Mapping[str, Any]] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def options(self) -> tuple[str, ...]:
        return tuple(inspect.signature(self.build).parameters)

    def sweep(self, preset: str | None = None, **options: Any) -> Sweep:
        """The grid for ``options`` (None values: the set's or the preset's default)."""
        unknown = [k for k, v in options.items() if v is not None and k not in self.options]
        if unknown:
            flags = ", ".join("--" + k.replace("_", "-") for k in unknown)
            raise ScnError(f"experiment {self.name!r} takes no {flags}")
        kwargs: dict[str, Any] = {}
        if preset is not None:
            if preset not in self.presets:
                known = ", ".join(self.presets) or "none"
                raise ScnError(f"experiment {self.name!r} has no preset {preset!r}: "
                               f"presets: {known}")
            kwargs.update(self.presets[preset])
        kwargs.update({k: v for k, v in options.items() if v is not None})
        if "envs" in kwargs:
            kwargs["envs"] = expand_envs(kwargs["envs"])
        return self.build(**kwargs)


_PAPER_NEEDS = ("the mujoco and roboschool extras (pip install 'scn[mujoco,roboschool]') and the "
                "Atlas model (scn assets fetch roboschool); --envs mujoco runs the MuJoCo half")
QUICK = MappingProxyType({"algos": ("ppo",), "envs": ("HalfCheetah-v5", "Hopper-v5"),
                          "seeds": (1, 2), "budget": 250_000})

EXPERIMENTS: Mapping[str, ExperimentSet] = MappingProxyType({s.name: s for s in (
    ExperimentSet("scn-vs-mlp", scn_vs_mlp,
                  "sets 1+5: SCN-16 vs MLP-64, ES and PPO, MuJoCo and Roboschool (Figs. 4-5; "
                  "--sizes: Table 1)", needs=_PAPER_NEEDS,
                  presets=MappingProxyType({"quick": QUICK})),
    ExperimentSet("robustness", robustness,
                  "set 2: action/observation noise at test time, SCN-16 vs MLP-64 (Fig. 6)"),
    ExperimentSet("ablation", ablation,
                  "set 3: SCN-16 vs Linear vs MLP-16 trained alone, PPO (Fig. 7)",
                  needs=_PAPER_NEEDS),
    ExperimentSet("learned-structure", learned_structure,
                  "set 4: SCN-L, SCN-N and pseudo-SCN vs separately trained policies (Sec. 5.4)"),
    ExperimentSet("locomotor", locomotor,
                  "Sec. 6: Locomotor Net vs SCN-16 vs MLP-64 with ES (Fig. 10)"),
    ExperimentSet("driving", driving,
                  "set 6: SCN-16 vs MLP-64 on urban driving, ES and PPO (Table 2)",
                  needs="scn's urban driving envs (scn.envs.driving: scn/UnprotectedLeftTurn-v1, "
                        "scn/Merge-v1)"),
    ExperimentSet("atari", atari,
                  "set 7: SCN-8 vs MLP-512 (+ MLP-8) on 60 Atari games with PPO (Table 3, Fig. 9)",
                  needs="the Atari extra: pip install 'scn[atari]'"),
)})


def get_set(name: str) -> ExperimentSet:
    """The set called ``name``; an unknown name is a ScnError listing the known ones."""
    if name not in EXPERIMENTS:
        import difflib

        close = difflib.get_close_matches(name, list(EXPERIMENTS), n=1)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise ScnError(f"unknown experiment {name!r}{hint}: known: {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def grid_size(sweep: Sweep) -> str:
    """``N runs (A algos x E envs x P policies x S seeds), M evaluations``."""
    dims = [len({getattr(c, k) for c in sweep.cells})
            for k in ("algo", "env_id", "policy", "seed")]
    names = (("algo", "algos"), ("env", "envs"), ("policy", "policies"), ("seed", "seeds"))
    text = f"{len(sweep.cells)} runs (" + " x ".join(
        f"{n} {one if n == 1 else many}" for n, (one, many) in zip(dims, names, strict=True)) + ")"
    if sweep.evaluations:
        text += f", {len(sweep.evaluations)} evaluations"
    return text


def check_envs(sweep: Sweep, needs: str = "") -> None:
    """Make each env of the sweep once; a ScnError says which are unavailable and what they need.

    Anything making an env raises (an unknown id, a missing extra, an env whose code is missing)
    counts as unavailable.
    """
    from scn.envs import check_env_id, make_env

    problems: dict[str, str] = {}
    for env_id in dict.fromkeys(c.env_id for c in sweep.cells):
        try:
            check_env_id(env_id)
            make_env(env_id).close()
        except ScnError as e:
            problems[env_id] = str(e)
        except Exception as e:
            problems[env_id] = f"{env_id} cannot be made ({type(e).__name__}: {e})"
    if problems:
        n_envs = len({c.env_id for c in sweep.cells})
        first = next(iter(problems.values()))
        more = "" if len(problems) == 1 else \
            f" ({len(problems)} of {n_envs} envs unavailable: {', '.join(problems)})"
        hint = f". It needs {needs}" if needs else ""
        raise ScnError(f"experiment {sweep.name!r} cannot run here: {first}{more}{hint}")
