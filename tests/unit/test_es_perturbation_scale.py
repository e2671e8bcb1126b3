"""scripts/es_perturbation_scale.py: the action change of ES perturbations at theta_0."""

import numpy as np
import pytest

SCRIPT = "es_perturbation_scale"  # the conftest fixture ``script`` loads it


def test_no_perturbation_moves_nothing(script):
    m = script.measure("Pendulum-v1", "scn-16", sigma=0.0, members=4, steps=20)
    assert (m["change"], m["outside"], m["states"], m["length"]) == (0.0, 0.0, 20, 20)
    assert m["own 0-25"] == 0.0 and np.isnan(m["own 25-50"])  # no step past 20
    assert 0.0 < m["unperturbed"] < 0.1  # ES's near-zero initial output


def test_linear_change_is_sigma_times_the_input_norm(script):
    """a = K x + b: a perturbation moves an action by sigma (eps_K x + eps_b), whose mean square
    over members is sigma^2 (|x|^2 + 1); the script's RMS matches it to sampling error."""
    sigma, members, steps = 0.1, 400, 30
    m = script.measure("Pendulum-v1", "linear", sigma=sigma, members=members, steps=steps)
    # the states of a near-zero torque are, to the test's tolerance, those of no torque
    xs, _, _ = script.states("Pendulum-v1", lambda x, t: np.zeros((1, 1), np.float32), 0.05, 1,
                             steps)
    expected = sigma * np.sqrt(np.mean(np.sum(xs.astype(np.float64) ** 2, axis=1)) + 1)
    assert m["change"] == pytest.approx(expected, rel=0.1)
    assert m["params"] == 3 + 1
    # each member plays its own episode (Pendulum never ends early): a change on its own states
    assert m["length"] == steps and m["own 0-25"] > 0.0


def test_bad_policy_label_is_a_one_line_error(script, capsys):
    with pytest.raises(SystemExit) as exit_info:
        script.main(["Pendulum-v1", "scn-x"])
    assert exit_info.value.code == 2
    assert "malformed policy spec 'scn-x'" in capsys.readouterr().err
