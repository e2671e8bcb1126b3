"""scripts/reward_terms.py: a policy's return split into the env's reward terms."""

import jax
import pytest

from scn.envs import make_env
from scn.policies import make_policy, save_policy

SCRIPT = "reward_terms"  # the conftest fixture ``script`` loads it


def test_terms_add_up_to_the_return(script, tmp_path):
    """Hopper-v5's reward is survive + forward + ctrl (negative): the terms' sums are the return."""
    env = make_env("Hopper-v5")
    policy = make_policy("mlp-64", "ppo", env.observation_space, env.action_space)
    env.close()
    path = tmp_path / "policy.scn"
    save_policy(path, policy, policy.init(jax.random.key(0)))
    m = script.measure(str(path), "Hopper-v5", episodes=2, seed=3)
    terms = m["reward_survive"] + m["reward_forward"] + m["reward_ctrl"]
    assert m["return"] == pytest.approx(terms, rel=1e-6)
    assert m["length"] >= 1 and m["reward_survive"] > 0
    assert 0 <= m["always_zero"] < m["obs_size"] == 11


def test_missing_policy_file_is_a_one_line_error(script, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        script.main([str(tmp_path / "none.scn"), "Hopper-v5"])
    assert exit_info.value.code == 2
    assert "none.scn" in capsys.readouterr().err
