"""The `scn` CLI: parameter tables, one-line errors with exit code 2, the compilation cache."""

import json
import os
import subprocess
import sys

import pytest

from scn.cli import main


def test_help_lists_subcommands(scn_cli):
    res = scn_cli("--help")
    assert res.returncode == 0
    assert "params" in res.stdout and "demo" in res.stdout


def test_runs_as_a_module_under_another_main(tmp_path):
    """`python -m cProfile -m scn.cli` runs the CLI without making it `__main__` in
    `sys.modules`; tyro must still resolve the annotations of the CLI's classes."""
    proc = subprocess.run(
        [sys.executable, "-m", "cProfile", "-o", str(tmp_path / "prof.out"), "-m", "scn.cli",
         "params", "--policy", "scn-16", "mlp-64", "--algo", "es", "--obs-dim", "17",
         "--act-dim", "6", "--json"],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [r["params"] for r in json.loads(proc.stdout)] == [492, 5702]
    assert (tmp_path / "prof.out").stat().st_size > 0


def test_params_json_comparison(capsys):
    main(["params", "--policy", "scn-16", "mlp-64", "--algo", "es", "--obs-dim", "17",
          "--act-dim", "6", "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert [r["params"] for r in rows] == [492, 5702]
    # relative to MLP-64, the paper's baseline, wherever it is listed
    assert [r["percent"] for r in rows] == [round(100 * 492 / 5702, 2), 100.0]
    assert {r["percent_of"] for r in rows} == {"mlp-64"}
    assert rows[0]["log_std"] == 0 and rows[0]["spec"] == "scn1-16"  # explicit depth


@pytest.mark.parametrize(("policies", "algo", "of", "percent"), [
    (["scn-16", "mlp-64"], "ppo", "mlp-64", [round(100 * 764 / 5702, 2), 100.0]),
    (["mlp-64x64", "scn-16"], "ppo", "mlp-64x64", [100.0, round(100 * 764 / 5702, 2)]),
    (["scn-16", "linear"], "ppo", "scn-16 (first listed)", [100.0, round(100 * 108 / 764, 2)]),
    (["scn-16", "mlp-64x64x64"], "ppo", "scn-16 (first listed)", None),  # not the baseline
    (["scn-16", "mlp-64"], "es", "mlp-64", [round(100 * 492 / 5702, 2), 100.0]),
])
def test_params_percent_of_mlp64_else_of_first(policies, algo, of, percent, capsys):
    main(["params", "--policy", *policies, "--algo", algo, "--obs-dim", "17", "--act-dim", "6",
          "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert {r["percent_of"] for r in rows} == {of.removesuffix(" (first listed)")}
    if percent is not None:
        assert [r["percent"] for r in rows] == percent
    main(["params", "--policy", *policies, "--algo", algo, "--obs-dim", "17", "--act-dim", "6"])
    assert f"% of {of}" in capsys.readouterr().out  # the column header says which


def test_params_ppo_shows_log_std_separately(capsys):
    main(["params", "--policy", "scn-16", "--obs-dim", "17", "--act-dim", "6", "--json"])
    (row,) = json.loads(capsys.readouterr().out)
    assert (row["params"], row["log_std"], row["total"]) == (764, 6, 770)


def test_params_acktr_counts_the_network_acktr_trains(capsys):
    """ACKTR's continuous variant reads [obs, previous obs]: HalfCheetah's 17 observations
    are 34 inputs (scn-16: 34*16+16 + 16*16+16 + 16*6 + 34*6+6 = 1138); its discrete variant
    reads the observation alone."""
    from scn.policies import count_params
    from scn.trainers import RunSpec
    from scn.trainers.acktr import ACKTRConfig, ContinuousACKTR

    learner = ContinuousACKTR(RunSpec("HalfCheetah-v5", "scn-16", 1, 10_000), ACKTRConfig())
    trained = count_params(learner.policy).network
    learner.close()
    main(["params", "--policy", "scn-16", "--algo", "acktr", "--env", "HalfCheetah-v5",
          "--json"])
    (row,) = json.loads(capsys.readouterr().out)
    assert row["params"] == trained == 1138
    main(["params", "--policy", "scn-16", "--algo", "acktr", "--obs-dim", "17", "--act-dim",
          "6", "--discrete", "--json"])
    (row,) = json.loads(capsys.readouterr().out)
    assert row["params"] == 17 * 16 + 16 + 16 * 16 + 16 + 16 * 6 + 17 * 6 + 6


def test_params_table_from_env(capsys):
    main(["params", "--policy", "scn-16", "mlp-64", "--env", "Pendulum-v1"])
    out = capsys.readouterr().out
    # Pendulum: 3 obs, 1 action.
    # scn-16 = 3*16+16 + 16*16+16 + 16 + 3+1 = 356; mlp-64 = 3*64+64 + 64*64+64 + 64+1 = 4481
    assert "356" in out and "4481" in out and "log-std" in out


def test_params_discrete(capsys):
    main(["params", "--policy", "cnn-scn-8", "--obs-dim", "4", "84", "84", "--act-dim", "6",
          "--discrete", "--json"])
    (row,) = json.loads(capsys.readouterr().out)
    assert row["head"] == "categorical" and row["log_std"] == 0


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--policy", "scn-", "--obs-dim", "3", "--act-dim", "1"], "malformed policy spec 'scn-'"),
        (["--policy", "scn-0", "--obs-dim", "3", "--act-dim", "1"], "malformed policy spec"),
        (["--policy", "mlp--3", "--obs-dim", "3", "--act-dim", "1"], "malformed policy spec"),
        (["--policy", "foo", "--obs-dim", "3", "--act-dim", "1"], "unknown policy spec 'foo'"),
        (["--policy", "cnn-scn-8", "--obs-dim", "17", "--act-dim", "2"], "needs image"),
        (["--policy", "scn-8", "--obs-dim", "4", "84", "84", "--act-dim", "2"], "need a CNN spec"),
        (["--policy", "scn-16", "--env", "HalfCheetahh-v5"], "did you mean HalfCheetah-v5"),
        (["--policy", "scn-16", "--env", "Blackjack-v1"], "unsupported observation space"),
        (["--policy", "scn-16", "--obs-dim", "3"], "--act-dim"),
        (["--policy", "scn-16", "--obs-dim", "3", "--act-dim", "0"], "positive"),
    ],
)
def test_bad_input_one_line_exit_2(args, fragment, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["params", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("scn: error:") and fragment in lines[0], err


def test_bad_input_from_the_console_script(scn_cli):
    """The same through the real entry point: one line, no traceback."""
    res = scn_cli("params", "--policy", "foo", "--obs-dim", "3", "--act-dim", "1")
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.startswith("scn: error: unknown policy spec 'foo'")
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr


def test_unsupported_observation_space_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["params", "--policy", "scn-16", "--env", "Taxi-v4"])  # Discrete observations
    assert exc.value.code == 2
    assert "unsupported observation space" in capsys.readouterr().err


def test_missing_optional_dependency(monkeypatch, capsys):
    # Pretend the mujoco extra is not installed: importing it fails.
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(SystemExit) as exc:
        main(["params", "--policy", "scn-16", "--env", "Hopper-v5"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("scn: error:") and "pip install 'scn[mujoco]'" in err
    assert len(err.splitlines()) == 1


def test_missing_atari_dependency(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ale_py", None)
    with pytest.raises(SystemExit) as exc:
        main(["params", "--policy", "cnn-scn-8", "--env", "ALE/Pong-v5"])
    assert exc.value.code == 2
    assert "pip install 'scn[atari]'" in capsys.readouterr().err


@pytest.mark.parametrize("env, expected", [
    ({"XDG_CACHE_HOME": "{tmp}"}, "{tmp}/scn/jax"),
    ({"XDG_CACHE_HOME": "{tmp}", "JAX_COMPILATION_CACHE_DIR": "{tmp}/mine"}, "{tmp}/mine"),
    ({"XDG_CACHE_HOME": "{tmp}", "SCN_COMPILATION_CACHE": "0"}, "None"),
])
def test_compilation_cache_location(tmp_path, env, expected):
    environ = {k: v for k, v in os.environ.items()
               if k not in ("JAX_COMPILATION_CACHE_DIR", "SCN_COMPILATION_CACHE")}
    environ.update({k: v.format(tmp=tmp_path) for k, v in env.items()})
    code = ("import jax; from scn.cli import enable_compilation_cache; enable_compilation_cache(); "
            "jax.jit(lambda x: x + 1)(1.0); print(jax.config.jax_compilation_cache_dir)")
    out = subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == expected.format(tmp=tmp_path)


_BLAS_THREADS = """
import contextlib, ctypes, io
from scn.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
    main(["--help"])
import jax.numpy as jnp
jnp.linalg.eigh(jnp.eye(3))  # loads the OpenBLAS behind jaxlib's LAPACK
counts = set()
for path in {line.split()[-1] for line in open("/proc/self/maps") if "openblas" in line}:
    lib = ctypes.CDLL(path)
    for name in ("scipy_openblas_get_num_threads", "scipy_openblas_get_num_threads64_"):
        if hasattr(lib, name):
            counts.add(getattr(lib, name)())
print(sorted(counts))
"""


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc/self/maps")
@pytest.mark.parametrize("given, expected", [(None, "[1]"), ("2", "[2]")])
def test_the_cli_runs_openblas_on_one_thread_unless_told(given, expected):
    """Idle OpenBLAS workers spin; two ACKTR runs side by side slowed each other ~8x."""
    environ = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given:
        environ["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", _BLAS_THREADS], env=environ,
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == expected


def _info(steps, total=1000, ret=None):
    from scn.trainers import ProgressInfo

    return ProgressInfo(steps, total, 123.0, ret)


def test_progress_log_when_stderr_is_not_a_terminal(monkeypatch, capsys):
    """Not a TTY (capsys): one line after the first iteration, then every 10% of the budget or
    every 30 s, and at the end; --no-progress: nothing."""
    from scn import cli

    clock = [0.0]
    monkeypatch.setattr(cli.time, "monotonic", lambda: clock[0])
    with cli.progress_bar(True) as report:
        for steps in range(50, 1001, 50):  # 20 iterations, one second each
            clock[0] += 1.0
            report(_info(steps, ret=-5.0 if steps > 100 else None))
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "scn: progress: 50/1,000 steps (5%), 123 steps/s, recent return -"
    assert [ln.split()[2] for ln in lines] == [f"{n:,}/1,000" for n in
                                              (50, 150, 250, 350, 450, 550, 650, 750, 850,
                                               950, 1000)]
    assert lines[-1].endswith("recent return -5.0")

    with cli.progress_bar(True) as report:  # a long iteration: every 30 s instead
        for steps in (10, 11, 12, 13):
            clock[0] += 20.0
            report(_info(steps))
    assert [ln.split()[2] for ln in capsys.readouterr().err.splitlines()] == \
        ["10/1,000", "12/1,000"]

    with cli.progress_bar(False) as report:
        assert report is None
    assert capsys.readouterr().err == ""


def test_policy_spec_case_is_normalised(tmp_path, monkeypatch, capsys):
    """SCN-16 is scn-16: in the default run directory, in config.json and in a sweep's plan."""
    import scn.trainers.base as base
    from scn.cli import train_cmd

    assert str(train_cmd()(env="Pendulum-v1", policy=" SCN-16").out_dir()) == \
        "runs/Pendulum-v1/ppo/scn-16/seed-1"

    class Stop(BaseException):
        pass

    def stop(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(base, "_run", stop)  # the run directory is made; no training
    monkeypatch.setenv("SCN_COMPILATION_CACHE", "0")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(Stop):
        main(["train", "--env", "Pendulum-v1", "--policy", "SCN-16", "--total-timesteps", "256",
              "--ppo.num-steps", "256", "--ppo.num-minibatches", "4", "--no-progress"])
    config = json.loads((tmp_path / "runs/Pendulum-v1/ppo/scn-16/seed-1/config.json").read_text())
    assert config["policy"] == "scn-16"

    main(["sweep", "--envs", "Pendulum-v1", "--policies", "SCN-16", "scn-16", "MLP-64",
          "--seeds", "1", "--dry-run", "--json"])
    plan = json.loads(capsys.readouterr().out)
    assert [r["policy"] for r in plan["runs"]] == ["scn-16", "mlp-64"]
