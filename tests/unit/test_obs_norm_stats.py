"""scripts/obs_norm_stats.py: variance bands and normalised values of a policy's normaliser."""

import jax
import numpy as np
import pytest

from scn.policies import ActionSpace, make_policy
from scn.policies.params import save_policy
from scn.running_stats import RunningMeanStd

SCRIPT = "obs_norm_stats"  # the conftest fixture ``script`` loads it


def policy_file(tmp_path, var, min_var=None, clip=10.0):
    var = np.asarray(var, np.float64)
    policy = make_policy("linear", "ppo", var.shape, ActionSpace.box(1))
    norm = RunningMeanStd(np.zeros(var.shape), var, 100.0)
    path = tmp_path / "policy.scn"
    save_policy(path, policy, policy.init(jax.random.key(0)), norm, obs_clip=clip,
                obs_min_var=min_var)
    return str(path)


def test_bands_and_normalised_values(script, tmp_path):
    # one dead entry, then stds 0.01 (var 1e-4), 0.1 (1e-2) and 1: a value of 1 becomes ~100,
    # just under 10 (VecNormalize's 1e-8 under the root) and ~1 standard deviations; one of the
    # three entries that moved reaches the clip of 10
    path = policy_file(tmp_path, [0.0, 1e-4, 1e-2, 1.0])
    m = script.measure(path)
    assert m["entries"] == 4 and m["bands"] == [1, 1, 1, 1]
    assert m["median_z"] == pytest.approx(10.0, rel=1e-3)
    assert m["clipped"] == pytest.approx(1 / 3)
    assert script.measure(path, start=3)["bands"] == [0, 0, 0, 1]


def test_a_variance_floor_is_the_policys_own(script, tmp_path):
    path = policy_file(tmp_path, [1e-4, 1e-4], min_var=1e-2)  # ES: std at least 0.1
    m = script.measure(path, value=0.5)
    assert m["median_z"] == pytest.approx(5.0) and m["clipped"] == 0.0


def test_an_empty_slice_is_an_error(script, tmp_path, capsys):
    path = policy_file(tmp_path, [1.0, 1.0])
    with pytest.raises(SystemExit, match="no observation entries in"):
        script.main([path, "--start", "5"])
