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


def test_params_json_comparison(capsys):
    main(["params", "--policy", "scn-16", "mlp-64", "--algo", "es", "--obs-dim", "17",
          "--act-dim", "6", "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert [r["params"] for r in rows] == [492, 5702]
    assert [r["percent_of_first"] for r in rows] == [100.0, round(100 * 5702 / 492, 2)]
    assert rows[0]["log_std"] == 0 and rows[0]["spec"] == "scn-16"


def test_params_ppo_shows_log_std_separately(capsys):
    main(["params", "--policy", "scn-16", "--obs-dim", "17", "--act-dim", "6", "--json"])
    (row,) = json.loads(capsys.readouterr().out)
    assert (row["params"], row["log_std"], row["total"]) == (764, 6, 770)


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
def test_bad_input_one_line_exit_2(args, fragment, scn_cli):
    res = scn_cli("params", *args)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("scn: error:")]
    assert len(lines) == 1 and fragment in lines[0], res.stderr
    assert "Traceback" not in res.stderr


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
