"""`scn bench env` / `scn bench policy`: raw env steps/s for JAX-native and host env ids."""

import json

import pytest

from scn.bench import bench_env
from scn.cli import main


@pytest.fixture(autouse=True)
def _point_mass_registered(point_mass):
    """The tests here use the point-mass env of conftest.py."""


def test_bench_jax_env_counts_batched_steps():
    r = bench_env("scn-test/PointMass-v0", num_envs=32, steps=200)
    assert r.backend == "jax" and r.steps == 32 * 200 and r.steps_per_second > 0


def test_bench_host_env_json(capsys):
    main(["bench", "env", "--env", "InvertedPendulum-v5", "--num-envs", "2", "--steps", "50",
          "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["backend"] == "gymnasium" and out["steps"] == 100 and out["steps_per_second"] > 0


def test_bench_policy_prints_both_paths(capsys):
    main(["bench", "policy", "--policy", "mlp-64", "--repeats", "20"])
    out = capsys.readouterr().out
    assert "numpy" in out and "jitted JAX" in out


@pytest.mark.parametrize("args, message", [
    (["--env", "InvertedPendulum-v5", "--steps", "0"], "at least 1"),
    (["--env", "HalfCheetah-v9"], "unknown env id"),
    (["--env", "InvertedPendulum-v5", "--backend", "jax"], "JAX-native"),
])
def test_bench_bad_input(args, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench", "env", *args])
    assert e.value.code == 2 and message in capsys.readouterr().err
