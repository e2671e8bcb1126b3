"""Experiment sets: their grids (cells and evaluations), bad input, and the sweep manifest."""

import dataclasses
import json
from collections import Counter

import pytest
import tyro

from scn.cli import given_config_flags, main, run_config, train_cmd
from scn.errors import ScnError
from scn.experiments import sets
from scn.experiments.sweep import (
    Cell,
    Evaluation,
    Sweep,
    load_manifest,
    write_manifest,
)
from scn.policies import parse_spec
from scn.trainers.base import base_config, config_record
from scn.trainers.es import ESConfig
from scn.trainers.ppo import ATARI_PPO, PROTOCOLS, PPOConfig


def dims(sweep):
    return {k: sorted({getattr(c, k) for c in sweep.cells}, key=str)
            for k in ("algo", "env_id", "policy", "seed", "total_timesteps")}


# -- grids -------------------------------------------------------------------------------------
def test_scn_vs_mlp_defaults_are_the_papers():
    sw = sets.scn_vs_mlp()
    assert len(sw.cells) == 2 * 12 * 2 * 5 and sw.evaluations == ()
    d = dims(sw)
    assert d["algo"] == ["es", "ppo"] and d["policy"] == ["mlp-64", "scn-16"]
    assert d["seed"] == [1, 2, 3, 4, 5] and d["total_timesteps"] == [2_000_000]
    # Table 1's 12 rows: six MuJoCo, six Roboschool tasks
    assert set(d["env_id"]) == {"HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5",
                                "Humanoid-v5", "Swimmer-v5", "HalfCheetahBulletEnv-v0",
                                "HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "AntBulletEnv-v0",
                                "HumanoidBulletEnv-v0", "scn/AtlasForwardWalkBulletEnv-v0"}
    # seed-major: every cell of seed 1 comes before any of seed 2
    assert [c.seed for c in sw.cells[:48]] == [1] * 48
    assert all(isinstance(c.config, PPOConfig if c.algo == "ppo" else ESConfig)
               for c in sw.cells)


def test_env_groups_expand():
    s = sets.get_set("scn-vs-mlp")
    robo = s.sweep(envs=("roboschool",), seeds=(1,), algos=("ppo",))
    assert [c.env_id for c in robo.cells][::2] == list(sets.ROBOSCHOOL_ENVS)
    mixed = s.sweep(envs=("mujoco", "Hopper-v5", "roboschool"), seeds=(1,), algos=("ppo",))
    assert len(mixed.cells) == 2 * 12  # each id once
    assert sets.expand_envs(("paper",)) == sets.PAPER_ENVS


def test_scn_vs_mlp_sizes_and_algos():
    sw = sets.scn_vs_mlp(sizes=(64, 32, 16, 8, 4), algos=("ppo",), envs=("Hopper-v5",),
                         seeds=(1,))
    assert [c.policy for c in sw.cells] == ["scn-16", "mlp-64", "scn-64", "scn-32", "scn-8",
                                            "scn-4", "mlp-32", "mlp-16", "mlp-8", "mlp-4"]
    assert {c.algo for c in sw.cells} == {"ppo"}
    # PPO: the paper's size sweep keeps two hidden layers
    assert parse_spec("scn-8", "ppo").hidden == (8, 8)


def test_quick_preset_and_overrides():
    s = sets.get_set("scn-vs-mlp")
    sw = s.sweep("quick")
    assert len(sw.cells) == 8
    assert dims(sw)["env_id"] == ["HalfCheetah-v5", "Hopper-v5"]
    assert dims(sw)["algo"] == ["ppo"] and dims(sw)["seed"] == [1, 2]
    assert dims(sw)["total_timesteps"] == [250_000]
    # explicit options win over the preset; None means "not given"
    sw = s.sweep("quick", seeds=(3,), budget=None)
    assert dims(sw)["seed"] == [3] and dims(sw)["total_timesteps"] == [250_000]


def test_robustness_evaluations():
    sw = sets.robustness(envs=("Hopper-v5",), seeds=(1, 2))
    assert len(sw.cells) == 4 and {c.algo for c in sw.cells} == {"ppo"}
    assert {c.policy for c in sw.cells} == {"scn-16", "mlp-64"}
    # per run: one noise-free evaluation, then action and obs noise at each positive std
    assert len(sw.evaluations) == 4 * (1 + 2 * 4)
    kinds = Counter((e.noise, e.noise_std) for e in sw.evaluations)
    assert kinds[("none", 0.0)] == 4 and kinds[("action", 0.5)] == 4 and kinds[("obs", 1.0)] == 4
    assert all(e.episodes == 10 and e.module == "full" and e.kind == "run"
               for e in sw.evaluations)
    outputs = {e.output for e in sw.evaluations}
    assert "evals/Hopper-v5/ppo/scn-16/seed-2/full_obs_0.1.json" in outputs
    assert "evals/Hopper-v5/ppo/mlp-64/seed-1/full_none_0.json" in outputs
    assert len(outputs) == len(sw.evaluations)


def test_ablation_mlp_is_the_size_of_scns_nonlinear_module():
    sw = sets.ablation(envs=("Hopper-v5",), seeds=(1,))
    assert [c.policy for c in sw.cells] == ["scn-16", "linear", "mlp-16"]
    assert parse_spec("mlp-16", "ppo").hidden == parse_spec("scn-16", "ppo").hidden == (16, 16)


def test_learned_structure_evaluations():
    sw = sets.learned_structure(envs=("Hopper-v5",), seeds=(1,), algos=("ppo",))
    assert [c.policy for c in sw.cells] == ["scn-16", "linear", "mlp-16"]
    got = {(e.kind, e.label, e.module, e.noise) for e in sw.evaluations}
    assert got == {("run", "scn-16", "full", "none"), ("run", "scn-16", "linear", "none"),
                   ("run", "scn-16", "nonlinear", "none"), ("run", "linear", "full", "none"),
                   ("run", "mlp-16", "full", "none"), ("pseudo", "pseudo-scn-16", "full", "none")}
    (pseudo,) = [e for e in sw.evaluations if e.kind == "pseudo"]
    assert [c.policy for c in pseudo.sources] == ["linear", "mlp-16"]
    assert pseudo.output == "evals/Hopper-v5/ppo/pseudo-scn-16/seed-1/full_none_0.json"
    scn_l = next(e for e in sw.evaluations if e.module == "linear")
    assert scn_l.output == "evals/Hopper-v5/ppo/scn-16/seed-1/linear_none_0.json"
    assert len(sets.learned_structure().evaluations) == 2 * 6 * 5 * 6


def test_locomotor_driving_atari_grids():
    loco = sets.locomotor(seeds=(1,))
    assert {c.algo for c in loco.cells} == {"es"}
    assert [c.policy for c in loco.cells[:3]] == ["loco-16", "scn-16", "mlp-64"]
    drive = sets.driving(seeds=(1,))
    assert dims(drive)["env_id"] == ["scn/Merge-v1", "scn/UnprotectedLeftTurn-v1"]
    assert {c.backend for c in drive.cells} == {"jax"}  # ES too: the one switch
    assert {c.config.population for c in drive.cells if c.algo == "es"} == {120}
    assert {c.config.ent_coef for c in drive.cells if c.algo == "ppo"} == {0.03}
    assert drive.cells[0].run_dir == "scn_UnprotectedLeftTurn-v1/es/scn-16/seed-1"
    atari = sets.atari(overrides={"ppo": {"num_envs": 4}})
    assert dims(atari)["seed"] == [0, 1, 2] and dims(atari)["total_timesteps"] == [10_000_000]
    assert {c.policy for c in atari.cells} == {"cnn-scn-8", "cnn-mlp-512", "cnn-mlp-8"}
    cfg = atari.cells[0].config
    assert (cfg.num_envs, cfg.num_steps, cfg.learning_rate, cfg.ent_coef) == (4, 128, 2.5e-4,
                                                                              0.01)
    assert cfg.anneal_clip and cfg.clip_coef == 0.1 and not cfg.norm_obs
    assert len(dims(atari)["env_id"]) == 60 and "PongNoFrameskip-v4" in dims(atari)["env_id"]
    more = sets.atari(envs=("PongNoFrameskip-v4",), seeds=(0,), policies=("scn-4",))
    assert [c.policy for c in more.cells] == ["cnn-scn-8", "cnn-mlp-512", "cnn-mlp-8",
                                              "cnn-scn-4"]


def test_config_overrides_per_trainer():
    sw = sets.scn_vs_mlp(envs=("Hopper-v5",), seeds=(1,),
                         overrides={"ppo": {"num_steps": 64}, "es": {"population": 4}})
    by_algo = {c.algo: c.config for c in sw.cells}
    assert by_algo["ppo"] == PPOConfig(protocol="baselines-2018", num_steps=64)
    assert by_algo["es"] == ESConfig(population=4)
    # an override equal to the class default still replaces the set's own setting
    drive = sets.driving(seeds=(1,), overrides={"ppo": {"ent_coef": 0.0}})
    assert {c.config.ent_coef for c in drive.cells if c.algo == "ppo"} == {0.0}
    with pytest.raises(ScnError, match="settings for es were given, but the grid trains with ppo"):
        sets.driving(seeds=(1,), algos=("ppo",), overrides={"es": {"sigma": 0.2}})
    with pytest.raises(ScnError, match="has no field"):
        sets.ablation(overrides={"ppo": {"no_such_field": 1}})


def test_the_paper_sets_run_ppo_as_the_paper_could():
    """The MuJoCo / Roboschool sets train PPO under ppo2 of early 2018 (constant lr, raw
    actions, the running return never reset), the later ppo2 one override away; driving and
    Atari keep their own settings (Atari anneals its lr under either protocol)."""
    paper = [sets.scn_vs_mlp(envs=("Hopper-v5",), seeds=(1,), algos=("ppo",)),
             sets.robustness(envs=("Hopper-v5",), seeds=(1,)),
             sets.ablation(envs=("Hopper-v5",), seeds=(1,)),
             sets.learned_structure(envs=("Hopper-v5",), seeds=(1,), algos=("ppo",))]
    for sw in paper:
        assert {c.config.parts for c in sw.cells} == {PROTOCOLS["baselines-2018"]}
        assert {c.config.protocol for c in sw.cells} == {"baselines-2018"}
    later = sets.scn_vs_mlp(envs=("Hopper-v5",), seeds=(1,), algos=("ppo",),
                            overrides={"ppo": {"protocol": "baselines-2019"}})
    assert {c.config for c in later.cells} == {PPOConfig()}
    one_part = sets.scn_vs_mlp(envs=("Hopper-v5",), seeds=(1,), algos=("ppo",),
                               overrides={"ppo": {"anneal_lr": True}})
    assert {c.config.parts for c in one_part.cells} == {
        PROTOCOLS["baselines-2018"]._replace(anneal_lr=True)}
    drive = {c.config for c in sets.driving(seeds=(1,), algos=("ppo",)).cells}
    assert drive == {sets.DRIVING_PPO} and sets.DRIVING_PPO.protocol == "baselines-2019"
    atari = sets.atari(seeds=(0,), envs=("PongNoFrameskip-v4",)).cells
    assert {c.config.parts.anneal_lr for c in atari} == {True}


# -- one config per cell: the env family's defaults -------------------------------------------
ATARI_IDS = ("PongNoFrameskip-v4", "BreakoutNoFrameskip-v4@repeat_action_probability=0.25")


@pytest.mark.parametrize("env", ATARI_IDS)
def test_an_atari_game_starts_from_the_families_settings_everywhere(env):
    """``base_config`` decides once: a bare cell, a cell of overrides, every set's grid (the
    MuJoCo sets' own PPO says nothing about a game) and ``scn sweep``'s grid give the same."""
    assert base_config("ppo", env) == ATARI_PPO and base_config("ppo", env) != PPOConfig()
    assert base_config("ppo", env, sets.PAPER_PPO) == ATARI_PPO  # the family's win
    assert base_config("ppo", "Hopper-v5", sets.PAPER_PPO) == sets.PAPER_PPO
    assert base_config("ppo", "Hopper-v5") == PPOConfig()
    assert base_config("es", env) == ESConfig()  # ES has no Atari settings of its own
    tiny = {"num_envs": 1, "num_steps": 32}
    want = dataclasses.replace(ATARI_PPO, **tiny)
    assert Cell("ppo", env, "cnn-scn-8", 0, 64).config == ATARI_PPO
    assert Cell("ppo", env, "cnn-scn-8", 0, 64, tiny).config == want
    built = [sets.atari(envs=(env,), seeds=(0,), overrides={"ppo": tiny}),
             sets.scn_vs_mlp(envs=(env,), seeds=(0,), algos=("ppo",), overrides={"ppo": tiny}),
             sets.ablation(envs=(env,), seeds=(0,), overrides={"ppo": tiny})]
    for sw in built:
        assert {c.config for c in sw.cells} == {want}, sw.name
        assert {c.config.protocol for c in sw.cells} == {"baselines-2019"}
    assert {c.config for c in sets.grid(("ppo",), (env,), ("cnn-scn-8",), (0,), 64, {"ppo": tiny},
                                        bases={})} == {want}
    # beside a MuJoCo task in one set, each env keeps its own
    mixed = sets.scn_vs_mlp(envs=(env, "Hopper-v5"), seeds=(1,), algos=("ppo",))
    assert {c.env_id: c.config for c in mixed.cells} == {env: ATARI_PPO,
                                                         "Hopper-v5": sets.PAPER_PPO}


@pytest.mark.parametrize("env", ATARI_IDS)
@pytest.mark.parametrize("overrides", [
    {},
    {"num_envs": 1, "num_steps": 32, "num_minibatches": 2},
    # back to a class default that the family's settings change
    {"norm_obs": True, "ent_coef": 0.0, "anneal_clip": False},
    # a part left to another protocol: None, where the family's settings say True
    {"protocol": "baselines-2018", "anneal_lr": None},
])
def test_a_cells_command_line_trains_exactly_the_cell(env, overrides):
    """``Cell.train_args`` writes the differences from the config ``scn train`` starts from on
    the env, and ``scn train`` (``run_config``) rebuilds the cell's config from them: the
    local and Ray executors' runs write the ``config.json`` that the cell expects."""
    cell = Cell("ppo", env, "cnn-scn-8", 0, 64, overrides)
    args = cell.train_args("/tmp/x", resume=False)
    flags = [a for a in args if a.startswith("--ppo.")]
    assert len(flags) == len(overrides)  # only what differs from the family's settings
    cmd = tyro.cli(train_cmd(), args=args[1:])
    config = run_config("ppo", cmd.env, cmd.ppo, given_config_flags(args))
    assert config == cell.config
    assert config_record(config) == config_record(cell.config)
    assert (config.anneal_lr, config.clip_actions) == (cell.config.anneal_lr,
                                                       cell.config.clip_actions)


def test_registry_lists_every_set():
    assert list(sets.EXPERIMENTS) == ["scn-vs-mlp", "robustness", "ablation", "learned-structure",
                                      "locomotor", "driving", "atari"]
    for s in sets.EXPERIMENTS.values():
        assert s.build.__doc__ and s.reproduces
        assert s.sweep().cells  # the defaults build


# -- bad input ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("kwargs", "fragment"), [
    ({"budget": 0}, "budget must be a positive"),
    ({"budget": -5}, "budget must be a positive"),
    ({"seeds": ()}, "empty grid: no seeds"),
    ({"seeds": (1, -2)}, "non-negative"),
    ({"envs": ()}, "empty grid: no envs"),
    ({"algos": ()}, "empty grid: no algos"),
    ({"algos": ("a2c",)}, "trains with ppo, es, acktr only"),
    ({"sizes": (0,)}, "sizes must be positive"),
    ({"overrides": {"ppo": {"num_stepz": 3}}}, "has no field(s) num_stepz"),
    ({"overrides": {"ppo": {"num_minibatches": 7}}}, "must divide"),
])
def test_bad_options(kwargs, fragment):
    with pytest.raises(ScnError) as err:
        sets.scn_vs_mlp(**kwargs)
    assert fragment in str(err.value)


def test_unknown_set_option_and_preset():
    with pytest.raises(ScnError, match=r"unknown experiment 'scn-vs-mpl' .*did you mean "
                                       r"scn-vs-mlp.*known: scn-vs-mlp, robustness"):
        sets.get_set("scn-vs-mpl")
    with pytest.raises(ScnError, match="'robustness' takes no --sizes"):
        sets.get_set("robustness").sweep(sizes=(4,))
    with pytest.raises(ScnError, match="has no preset 'slow': presets: quick"):
        sets.get_set("scn-vs-mlp").sweep("slow")
    with pytest.raises(ScnError, match="ppo only"):
        sets.atari(algos=("es",))


def test_bad_cells_and_evaluations():
    with pytest.raises(ScnError, match="malformed policy spec"):
        Cell("ppo", "Hopper-v5", "scn-0", 1, 100)
    with pytest.raises(ScnError, match="not available for ES"):
        Cell("es", "ALE/Pong-v5", "cnn-scn-8", 1, 100)
    with pytest.raises(ScnError, match="takes a PPOConfig"):
        Cell("ppo", "Hopper-v5", "scn-16", 1, 100, ESConfig())
    lin = Cell("ppo", "Hopper-v5", "linear", 1, 100)
    mlp = Cell("ppo", "Hopper-v5", "mlp-16", 1, 100)
    with pytest.raises(ScnError, match="std 0"):
        Evaluation("run", (lin,), noise="action", noise_std=0.0)
    with pytest.raises(ScnError, match="non-negative"):
        Evaluation("run", (lin,), noise="obs", noise_std=-1.0)
    with pytest.raises(ScnError, match="linear run and an mlp run"):
        Evaluation("pseudo", (mlp, lin))
    with pytest.raises(ScnError, match="share env, algo and seed"):
        Evaluation("pseudo", (lin, Cell("ppo", "Hopper-v5", "mlp-16", 2, 100)))
    with pytest.raises(ScnError, match="outside the sweep"):
        Sweep("x", (lin,), (Evaluation("run", (mlp,)),))
    with pytest.raises(ScnError, match="empty grid"):
        Sweep("x", ())
    with pytest.raises(ScnError, match="share Hopper-v5/ppo/linear/seed-1"):
        Sweep("x", (lin, Cell("ppo", "Hopper-v5", "linear", 1, 200)))


# -- cells as scn train commands ---------------------------------------------------------------
def test_train_args_parse_back_to_the_cell():
    cfg = PPOConfig(num_steps=64, num_minibatches=2, update_epochs=1, anneal_lr=False,
                    learning_rate=1e-3, norm_adv=False, protocol="baselines-2018",
                    clip_actions=True)
    cell = Cell("ppo", "InvertedPendulum-v5", "scn-16", 3, 256, cfg, checkpoint_every=1)
    args = cell.train_args("/tmp/x", resume=True)
    assert "--ppo.no-norm-adv" in args and "--ppo.clip-coef" not in args
    # a part left to the protocol takes a value, not a flag pair; one left as None is not given
    assert "--ppo.protocol" in args and "--ppo.reset-return" not in args
    at = args.index("--ppo.anneal-lr")
    assert args[at + 1] == "False" and args[args.index("--ppo.clip-actions") + 1] == "True"
    cmd = tyro.cli(train_cmd(), args=args[1:])
    assert cmd.ppo == cfg and cmd.resume and cmd.seed == 3 and cmd.total_timesteps == 256
    assert (cmd.ppo.anneal_lr, cmd.ppo.clip_actions, cmd.ppo.reset_return) == (False, True, None)
    assert cmd.checkpoint_every == 1 and cmd.out == "/tmp/x" and cmd.policy == "scn-16"
    es = Cell("es", "Hopper-v5", "scn-16", 1, 500, {"population": 4, "ray_address": "auto"})
    cmd = tyro.cli(train_cmd(), args=es.train_args("/tmp/y", resume=False)[1:])
    assert cmd.es == ESConfig(population=4, ray_address="auto") and not cmd.resume
    # the trainer's own config.json, less version and commit
    assert cell.expected_config()["ppo"]["num_steps"] == 64
    assert cell.expected_config()["algo"] == "ppo"


# -- the manifest ------------------------------------------------------------------------------
def test_manifest_round_trip(tmp_path):
    sw = sets.learned_structure(envs=("Hopper-v5",), seeds=(1, 2), budget=1000,
                                overrides={"ppo": {"num_steps": 64, "num_minibatches": 2}})
    assert Sweep.from_json(json.loads(json.dumps(sw.to_json()))) == sw
    write_manifest(sw, tmp_path)
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["experiment"] == "learned-structure" and doc["format"] == "scn-sweep"
    cell = doc["cells"][0]
    assert cell["path"] == "Hopper-v5/ppo/scn-16/seed-1" and cell["config"]["num_steps"] == 64
    ev = doc["evaluations"][-1]
    assert ev["path"] == "evals/Hopper-v5/es/pseudo-scn1-16/seed-2/full_none_0.json"
    assert ev["sources"] == ["Hopper-v5/es/linear/seed-2", "Hopper-v5/es/mlp1-16/seed-2"]
    assert load_manifest(tmp_path) == sw
    # a manifest with a setting this version does not know (a newer scn's) is refused, saying why
    doc["cells"][0]["config"]["a_later_setting"] = 1
    (tmp_path / "sweep.json").write_text(json.dumps(doc))
    with pytest.raises(ScnError, match=r"a_later_setting.*another version of scn may have"):
        load_manifest(tmp_path)


def test_manifest_merges_and_keeps_statuses(tmp_path):
    small = sets.scn_vs_mlp(envs=("Hopper-v5",), seeds=(1,), algos=("ppo",))
    write_manifest(small, tmp_path, {small.cells[0].run_dir: {"status": "failed",
                                                               "error": "boom"}})
    bigger = sets.scn_vs_mlp(envs=("Hopper-v5",), seeds=(2,), algos=("ppo",))
    merged = write_manifest(bigger, tmp_path)
    assert [c.seed for c in merged.cells] == [1, 1, 2, 2]
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["cells"][0]["error"] == "boom" and "status" not in doc["cells"][2]
    # another experiment shares the directory and its common runs
    other = sets.ablation(envs=("Hopper-v5",), seeds=(1,))
    shared = write_manifest(other, tmp_path)
    assert shared.name == "scn-vs-mlp+ablation"
    assert len([c for c in shared.cells if c.policy == "scn-16" and c.seed == 1]) == 1
    clashing = sets.ablation(envs=("Hopper-v5",), seeds=(1,), budget=1000)
    with pytest.raises(ScnError, match="with other settings"):
        write_manifest(dataclasses.replace(clashing, name="robustness"), tmp_path)


def test_corrupt_manifest_is_reported_and_kept(tmp_path):
    (tmp_path / "sweep.json").write_text("{not json")
    with pytest.raises(ScnError, match="corrupt"):
        write_manifest(sets.ablation(envs=("Hopper-v5",), seeds=(1,)), tmp_path)
    assert (tmp_path / "sweep.json").read_text() == "{not json"


# -- the CLI -----------------------------------------------------------------------------------
def test_experiment_list(capsys):
    main(["experiment", "list"])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 7 and lines[0].startswith("scn-vs-mlp")
    assert "240 runs (2 algos x 12 envs x 2 policies x 5 seeds)" in lines[0]
    assert "presets: quick" in lines[0] and "Table 3" in lines[-1]


@pytest.mark.parametrize(("args", "fragment"), [
    (["experiment", "run", "nope"], "unknown experiment 'nope'"),
    (["experiment", "run", "scn-vs-mlp", "--seeds"], "empty grid: no seeds"),
    (["experiment", "run", "scn-vs-mlp", "--seeds", "1,x"], "--seeds takes integers"),
    (["experiment", "run", "scn-vs-mlp", "--seeds", "1,-2"], "non-negative"),
    (["experiment", "run", "scn-vs-mlp", "--budget", "0"], "budget must be a positive"),
    (["experiment", "run", "scn-vs-mlp", "--envs", "HalfCheetah-v9"], "did you mean HalfCheetah"),
    (["experiment", "run", "atari"], "pip install 'scn[atari]'"),
    (["experiment", "run", "driving", "--envs", "scn/Merj-v0"], "did you mean scn/Merge-v1"),
    (["sweep", "--envs", "Hopper-v5", "--policies"], "empty grid: no policies"),
    (["sweep", "--envs", "Hopper-v5", "--executor", "ray", "--ray-address", "127.0.0.1:9"],
     "does not answer"),
    (["sweep", "--envs", "Hopper-v5", "--ray-address", "auto"], "needs the ray executor"),
    (["sweep", "--envs", "Hopper-v5", "--ray-files", "ship"], "--ray-files needs the ray executor"),
    (["sweep", "--envs", "Hopper-v5", "--executor", "ray", "--ray-runtime-env", "[1]"],
     "must be a JSON object"),
    (["sweep", "--envs", "Hopper-v5", "--executor", "ray", "--ray-runtime-env", "{pip"],
     "--ray-runtime-env is not JSON"),
])
def test_bad_cli_input(tmp_path, capsys, args, fragment):
    if "atari" in args:
        pytest.importorskip("scn.envs")
        try:
            import ale_py  # noqa: F401
        except ImportError:
            pass
        else:
            pytest.skip("ale-py is installed")
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("scn: error:") and fragment in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_ablation_mlp_has_exactly_the_nonlinear_stream_of_scn16():
    """ES's SCN-16 stream is one layer of 16, PPO's two: the ablation MLP follows each."""
    for algo, family in (("es", "es"), ("ppo", "ppo")):
        hidden = parse_spec("scn-16", family).hidden
        assert parse_spec(sets.ablation_mlp(algo), family).hidden == hidden
    assert (sets.ablation_mlp("es"), sets.ablation_mlp("ppo")) == ("mlp1-16", "mlp-16")
    sweep = sets.EXPERIMENTS["ablation"].sweep(budget=1000, seeds=(1,), envs=("Hopper-v5",),
                                          algos=("ppo", "es"))
    assert [(c.algo, c.policy) for c in sweep.cells] == [
        ("ppo", "scn-16"), ("ppo", "linear"), ("ppo", "mlp-16"),
        ("es", "scn-16"), ("es", "linear"), ("es", "mlp1-16")]
