"""The environment record (``scn.provenance``): what it holds, how run directories write it, that
resume and sweeps take another environment for no settings difference but say so, and how a
report counts environments."""

from __future__ import annotations

import importlib.metadata
import json
import re
from pathlib import Path

import pytest

from scn import provenance
from scn.experiments.report import environments
from scn.experiments.report.load import Run
from scn.experiments.sweep import Cell, plan_run
from scn.rundir import RunDir, config_diff, environment_note
from scn.trainers.ppo import PPOConfig

AVX2 = frozenset({"sse4_2", "avx", "avx2", "fma"})
AVX512 = AVX2 | {"avx512f", "avx512_vnni"}


def test_record_holds_versions_machine_and_xla_target():
    env = provenance.environment()
    assert set(env) == set(provenance.ORDER)
    assert env["jax"] == importlib.metadata.version("jax")
    assert env["mujoco"] == importlib.metadata.version("mujoco")
    assert re.fullmatch(r"3\.\d+\.\d+", env["python"])
    assert all(v is None or isinstance(v, str) for v in env.values())
    json.dumps(env)  # config.json holds it as it is


@pytest.mark.parametrize(("flags", "xla_flags", "isa"), [
    (AVX2, None, "AVX2"),
    (AVX2 - {"fma"}, None, "AVX"),
    (AVX512, None, "AVX512_VNNI"),
    (AVX512, "--xla_cpu_max_isa=AVX2", "AVX2"),
    (AVX512, "--xla_force_host_platform_device_count=2 --xla_cpu_max_isa=sse4_2", "SSE4_2"),
    (AVX2, "--xla_cpu_max_isa=AVX512", "AVX2"),  # a cap above the CPU does not raise it
    (frozenset({"fp", "asimd"}), None, None),  # not x86
])
def test_xla_cpu_isa_is_the_cpus_best_level_under_the_cap(flags, xla_flags, isa):
    assert provenance.xla_cpu_isa(flags, xla_flags) == isa


def test_xla_flags_are_read_when_the_record_is_made(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=SSE4_2")
    env = provenance.environment()
    assert env["xla_flags"] == "--xla_cpu_max_isa=SSE4_2"
    assert env["cpu_isa"] in (None, "SSE4_2")


def test_environment_diff_names_each_entry_and_ignores_a_missing_record():
    now = provenance.environment()
    assert provenance.environment_diff(None, now) == []
    assert provenance.environment_diff(now, now) == []
    old = {**now, "mujoco": "4.0.1", "envpool": None}
    cur = {**now, "mujoco": "4.2.0", "envpool": "1.2.5"}
    assert provenance.environment_diff(old, cur) == [
        "mujoco 4.0.1 there, 4.2.0 now", "envpool not installed there, 1.2.5 now"]
    assert provenance.environment_diff({**now, "xla_flags": "--x"}, {**now, "xla_flags": None}) \
        == ["xla_flags --x there, none now"]
    assert "not recorded" in provenance.describe(None)
    assert provenance.describe(cur).startswith(f"python {now['python']}, jax ")


# -- run directories ----------------------------------------------------------------------------
CONFIG = {"algo": "ppo", "env_id": "X-v0", "seed": 1, "ppo": {"lr": 1.0}}


def other_mujoco(path: Path) -> None:
    """Make the run's record say it was trained under another MuJoCo (no second install)."""
    cfg = json.loads((path / "config.json").read_text())
    cfg["environment"]["mujoco"] = "0.0.1"
    (path / "config.json").write_text(json.dumps(cfg))


def test_config_records_the_environment_and_comparisons_ignore_it(tmp_path):
    RunDir(tmp_path / "run", CONFIG).close()
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    assert stored["environment"] == provenance.environment()
    changed = {**stored, "environment": {**stored["environment"], "mujoco": "0.0.1"},
               "resumed_environments": [stored["environment"]]}
    assert config_diff(changed, CONFIG) == []  # no settings difference ...
    assert environment_note(changed) == (  # ... but said where a run is reused
        f"another environment (mujoco 0.0.1 there, {provenance.environment()['mujoco']} now)")
    assert environment_note(stored) == "" and environment_note(CONFIG) == ""  # unrecorded


def test_resume_in_another_environment_warns_and_records_it_once(tmp_path, capsys):
    path = tmp_path / "run"
    RunDir(path, CONFIG).close()
    other_mujoco(path)
    for _ in range(2):
        RunDir(path, CONFIG, resume=True).close()
        assert "resuming" in capsys.readouterr().err
    stored = json.loads((path / "config.json").read_text())
    assert stored["environment"]["mujoco"] == "0.0.1"
    assert stored["resumed_environments"] == [provenance.environment()]


def test_resuming_a_finished_run_changes_nothing(tmp_path, capsys):
    path = tmp_path / "run"
    RunDir(path, CONFIG).close()
    other_mujoco(path)
    (path / "summary.json").write_text("{}")
    before = (path / "config.json").read_bytes()
    RunDir(path, CONFIG, resume=True).close()
    assert (path / "config.json").read_bytes() == before and capsys.readouterr().err == ""


def test_sweep_skips_and_resumes_runs_of_another_environment_saying_so(tmp_path):
    c = Cell("ppo", "InvertedPendulum-v5", "scn-16", 1, 256,
             PPOConfig(num_steps=64, num_minibatches=2, update_epochs=1))
    path = tmp_path / c.run_dir
    path.mkdir(parents=True)
    cfg = {**c.expected_config(), "environment": provenance.environment()}
    (path / "config.json").write_text(json.dumps(cfg))
    assert plan_run(c, path).reason == ""
    other_mujoco(path)
    plan = plan_run(c, path)
    assert plan.action == "resume" and "mujoco 0.0.1 there" in plan.reason
    (path / "summary.json").write_text("{}")
    plan = plan_run(c, path)
    assert plan.action == "skip" and "mujoco 0.0.1 there" in plan.reason


# -- reports ------------------------------------------------------------------------------------
def run(env_id: str, seed: int, record: dict | None) -> Run:
    config = {} if record is None else {"environment": record}
    return Run(f"{env_id}/ppo/scn-16/seed-{seed}", env_id, "ppo", "scn-16", seed, 10, "finished",
               10, [], [], config=config)


def test_report_names_the_environments_and_the_tasks_that_pool_several():
    now = provenance.environment()
    old = {**now, "mujoco": "0.0.1"}
    same = [run("A-v0", 1, now), run("A-v0", 2, now), run("B-v0", 1, now)]
    assert environments.paragraph(same).endswith(
        f"the same for all 3 runs: {provenance.describe(now)}.")
    assert environments.task_notes(same) == []
    mixed = [*same, run("A-v0", 3, old), run("A-v0", 4, None)]
    text = environments.paragraph(mixed)
    assert f"3 different: mujoco {now['mujoco']} (3 runs); mujoco 0.0.1 (1 run); not recorded " \
        "(1 run)." in text
    assert f"Common to the recorded ones: python {now['python']}" in text
    assert environments.task_notes(mixed) == [
        "A-v0 pools runs trained in different environments (`config.json`'s `environment`): "
        f"mujoco {now['mujoco']} (2 runs); mujoco 0.0.1 (1 run); not recorded (1 run)"]
    assert "not recorded for any of the 2 runs" in environments.paragraph(
        [run("A-v0", 1, None), run("B-v0", 1, None)])
