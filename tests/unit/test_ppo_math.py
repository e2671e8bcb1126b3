"""GAE, the clipped PPO loss and the learning-rate schedule against hand-computed values;
the epochs' sample orders; the optimizer state's checkpoint layout; the policy's init gains; the
linear stream's and the critic's inputs (``linear_inputs``, ``critic_inputs``)."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import serialization

from scn.errors import ScnError
from scn.policies import ActionSpace, make_critic, make_policy
from scn.trainers.base import RunSpec
from scn.trainers.common import explained_variance, gae, linear_schedule, restore_layout
from scn.trainers.ppo import (
    HostCollector,
    PPOConfig,
    PPOLearner,
    epoch_permutations,
    make_optimizer,
    ppo_loss,
)


def test_gae_hand_computed():
    # T=3, one env; the episode ends with the step at t=1.
    rewards = jnp.array([[1.0], [1.0], [1.0]])
    values = jnp.array([[0.5], [0.5], [0.5]])
    dones = jnp.array([[0.0], [1.0], [0.0]])
    adv, ret = gae(rewards, values, dones, jnp.array([2.0]), gamma=0.9, gae_lambda=0.8)
    # t=2: 1 + 0.9*2.0 - 0.5 = 2.3
    # t=1: terminal: 1 - 0.5 = 0.5
    # t=0: delta 1 + 0.9*0.5 - 0.5 = 0.95; A = 0.95 + 0.9*0.8*0.5 = 1.31
    np.testing.assert_allclose(adv[:, 0], [1.31, 0.5, 2.3], rtol=1e-6)
    np.testing.assert_allclose(ret[:, 0], [1.81, 1.0, 2.8], rtol=1e-6)


def test_gae_lambda_one_is_discounted_return_minus_value():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    adv, _ = gae(jnp.asarray(r), jnp.asarray(v), jnp.zeros((6, 2)), jnp.zeros(2), 0.9, 1.0)
    disc = np.array([sum(0.9**k * r[t + k] for k in range(6 - t)) for t in range(6)])
    np.testing.assert_allclose(adv, disc - v, rtol=1e-5, atol=1e-6)


def test_clipped_loss_hand_computed():
    # Linear policy on 1-D obs with zero params: mean 0, log_std 0, so
    # logp(a) = -a^2/2 - log(2 pi)/2; choose old logp so the ratios are 0.5, 1.0, 1.5.
    policy = make_policy("linear", "ppo", (1,), ActionSpace.box(1))
    critic = make_critic((1,))
    params = {"policy": jax.tree.map(jnp.zeros_like, policy.init(jax.random.key(0))),
              "critic": jax.tree.map(jnp.zeros_like,
                                     critic.init(jax.random.key(1), jnp.zeros((1, 1))))}
    actions = jnp.array([[0.3], [-1.0], [2.0]])
    ratios = jnp.array([0.5, 1.0, 1.5])
    logp = -0.5 * actions[:, 0] ** 2 - 0.5 * jnp.log(2 * jnp.pi)
    mb = {"obs": jnp.ones((3, 1)), "times": jnp.zeros(3), "actions": actions,
          "logp": logp - jnp.log(ratios), "advantages": jnp.array([1.0, -1.0, 2.0]),
          "values": jnp.array([0.5, -0.1, 0.0]), "returns": jnp.array([1.0, 0.0, -1.0])}
    cfg = PPOConfig(norm_adv=False)
    loss, m = ppo_loss(params, mb, policy, critic, cfg)
    # surrogate: max(-A r, -A clip(r, .8, 1.2)) = [-0.5, 1.0, -2.4] -> mean -0.6333
    assert float(m["losses/policy_loss"]) == pytest.approx((-0.5 + 1.0 - 2.4) / 3, rel=1e-5)
    # values are 0; clipped values [0.3, 0.0, 0.0]; max squared errors [1, 0, 1] -> 0.5 * 2/3
    assert float(m["losses/value_loss"]) == pytest.approx(1 / 3, rel=1e-5)
    assert float(m["losses/entropy"]) == pytest.approx(0.5 * (1 + np.log(2 * np.pi)), rel=1e-5)
    assert float(m["losses/clipfrac"]) == pytest.approx(2 / 3)
    kl = ((0.5 - 1) - np.log(0.5) + (1.5 - 1) - np.log(1.5)) / 3
    assert float(m["losses/approx_kl"]) == pytest.approx(kl, rel=1e-4)
    assert float(loss) == pytest.approx(-0.6333333 + 0.5 / 3, rel=1e-5)
    # without value clipping the value loss is 0.5 * mean([1, 0, 1]) as well here; with an
    # entropy coefficient the loss drops by coef * entropy
    loss_ent, _ = ppo_loss(params, mb, policy, critic, PPOConfig(norm_adv=False, ent_coef=0.1))
    assert float(loss_ent) == pytest.approx(float(loss) - 0.1 * 0.5 * (1 + np.log(2 * np.pi)),
                                            rel=1e-5)


def test_advantage_normalisation_is_per_minibatch():
    policy = make_policy("linear", "ppo", (1,), ActionSpace.box(1))
    critic = make_critic((1,))
    params = {"policy": policy.init(jax.random.key(0)),
              "critic": critic.init(jax.random.key(1), jnp.zeros((1, 1)))}
    mb = {"obs": jnp.ones((4, 1)), "times": jnp.zeros(4), "actions": jnp.zeros((4, 1)),
          "values": jnp.zeros(4), "returns": jnp.zeros(4), "advantages": jnp.arange(4.0)}
    mb["logp"] = policy.dist(params["policy"], mb["obs"]).log_prob(mb["actions"])  # ratio 1
    _, m1 = ppo_loss(params, mb, policy, critic, PPOConfig())
    _, m2 = ppo_loss(params, {**mb, "advantages": 10 * mb["advantages"] + 3}, policy, critic,
                     PPOConfig())
    # with ratio 1 the surrogate is -mean(normalised A) = 0 for any affine rescaling
    assert abs(float(m1["losses/policy_loss"])) < 1e-6
    assert float(m1["losses/policy_loss"]) == pytest.approx(float(m2["losses/policy_loss"]),
                                                            abs=1e-6)


def test_epoch_permutations_are_permutations_fixed_by_seed_and_iteration():
    cfg = PPOConfig(num_envs=4, num_steps=8, update_epochs=3)
    perms = epoch_permutations(cfg, 7, 5)
    assert perms.shape == (3, 32) and perms.dtype == np.int32
    assert all(sorted(p) == list(range(32)) for p in perms)
    assert len({tuple(p) for p in perms}) == 3  # a new order every epoch
    np.testing.assert_array_equal(perms, epoch_permutations(cfg, 7, 5))  # a resumed run's
    assert not np.array_equal(perms, epoch_permutations(cfg, 7, 6))
    assert not np.array_equal(perms, epoch_permutations(cfg, 8, 5))


def test_linear_schedule():
    sched = linear_schedule(1.0, steps_per_update=10, num_updates=4)
    assert [float(sched(c)) for c in (0, 9, 10, 19, 20, 39)] == [1.0, 1.0, 0.75, 0.75, 0.5, 0.25]
    const = linear_schedule(3e-4, 10, 4, anneal=False)
    assert float(const(35)) == pytest.approx(3e-4)


def test_explained_variance():
    target = jnp.array([1.0, 2.0, 3.0, 4.0])
    assert float(explained_variance(target, target)) == 1.0
    assert float(explained_variance(jnp.zeros(4) + 2.5, target)) == pytest.approx(0.0)
    assert float(explained_variance(target, jnp.ones(4))) == 0.0



def test_checkpoint_of_another_layout_is_refused():
    """The optimizer state round-trips; one saved with the tree-layout Adam (scn before
    optax.flatten) is refused instead of half-loaded."""
    params = {"w": jnp.ones((3, 2)), "b": jnp.zeros(2)}
    flat = make_optimizer(PPOConfig(), 10)
    grads = jax.tree.map(jnp.ones_like, params)
    _, stepped = flat.update(grads, flat.init(params), params)
    restored = restore_layout(flat.init(params), serialization.to_state_dict(stepped), "ck")
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(stepped), strict=True):
        np.testing.assert_array_equal(a, b)
    tree = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(1e-3))
    with pytest.raises(ScnError, match="does not match this version's layout"):
        restore_layout(flat.init(params), serialization.to_state_dict(tree.init(params)), "ck")


def test_init_gains_reach_the_learners_policy():
    """``--ppo.init-out-gain`` / ``--ppo.init-linear-gain`` set the orthogonal gains of SCN's
    nonlinear output layer and linear controller in the learner's initial params."""
    run = RunSpec("scn/Merge-v1", "scn-16", 1, 64, backend="jax")
    cfg = PPOConfig(num_envs=2, num_steps=32, num_minibatches=2, init_out_gain=1.0,
                    init_linear_gain=0.0)
    learner = PPOLearner(run, cfg)
    try:
        body = learner.state.params["policy"]["params"]["body"]
        sv = np.linalg.svd(np.asarray(body["nonlinear"]["out"]["kernel"]), compute_uv=False)
        np.testing.assert_allclose(sv, 1.0, rtol=1e-5)
        np.testing.assert_array_equal(body["linear"]["kernel"], 0.0)
    finally:
        learner.close()


def test_linear_inputs_keep_the_linear_stream_off_the_later_entries():
    """``--ppo.linear-inputs 2`` on Pendulum (cos, sin, angular velocity): K's row for the
    angular velocity starts at 0 and stays exactly 0 through the updates, while the rows K
    reads and the nonlinear stream, which reads every entry, train."""
    run = RunSpec("Pendulum-v1", "scn-4", 1, 256)
    cfg = PPOConfig(num_steps=64, num_minibatches=2, update_epochs=2, linear_inputs=2)
    learner = PPOLearner(run, cfg)
    try:
        learner.start()
        start = jax.device_get(learner.state.params["policy"]["params"]["body"])
        np.testing.assert_array_equal(start["linear"]["kernel"][2:], 0.0)
        for iteration in range(3):
            learner.iterate(iteration)
        end = jax.device_get(learner.state.params["policy"]["params"]["body"])
    finally:
        learner.close()
    np.testing.assert_array_equal(end["linear"]["kernel"][2:], 0.0)
    assert not np.allclose(end["linear"]["kernel"][:2], start["linear"]["kernel"][:2])
    hidden = "hidden_0"  # the nonlinear stream's first layer, its row for the angular velocity
    assert not np.allclose(end["nonlinear"][hidden]["kernel"][2],
                           start["nonlinear"][hidden]["kernel"][2])


@pytest.mark.parametrize(("spec", "inputs", "message"), [
    ("mlp-8", 2, "mlp-8x8 has no linear stream over the observation"),
    ("scn-4", 4, "must be 1..3 observation entries"),
])
def test_linear_inputs_the_policy_cannot_take_are_refused(spec, inputs, message):
    with pytest.raises(ScnError, match=message):
        PPOLearner(RunSpec("Pendulum-v1", spec, 1, 256),
                   PPOConfig(num_steps=64, linear_inputs=inputs))


def test_critic_inputs_keep_the_value_function_off_the_later_entries():
    """``--ppo.critic-inputs 2`` (with ``--ppo.linear-inputs 2``) on Pendulum: the critic's and
    K's rows for the angular velocity start at 0 and stay exactly 0 through the updates, while
    the critic's other rows and its later layers train."""
    run = RunSpec("Pendulum-v1", "scn-4", 1, 256)
    cfg = PPOConfig(num_steps=64, num_minibatches=2, update_epochs=2, linear_inputs=2,
                    critic_inputs=2)
    learner = PPOLearner(run, cfg)
    try:
        learner.start()
        start = jax.device_get(learner.state.params)
        np.testing.assert_array_equal(start["critic"]["params"]["head"]["hidden_0"]["kernel"][2:],
                                      0.0)
        for iteration in range(3):
            learner.iterate(iteration)
        end = jax.device_get(learner.state.params)
    finally:
        learner.close()
    first, last = (p["critic"]["params"]["head"]["hidden_0"]["kernel"] for p in (start, end))
    np.testing.assert_array_equal(last[2:], 0.0)
    assert not np.allclose(last[:2], first[:2])
    np.testing.assert_array_equal(end["policy"]["params"]["body"]["linear"]["kernel"][2:], 0.0)
    assert not np.allclose(end["critic"]["params"]["head"]["hidden_1"]["kernel"],
                           start["critic"]["params"]["head"]["hidden_1"]["kernel"])


def test_critic_inputs_alone_leave_an_mlp_policy_whole():
    """``critic_inputs`` needs no linear stream: on an MLP policy only the critic is masked."""
    cfg = PPOConfig(num_steps=64, num_minibatches=2, update_epochs=2, critic_inputs=1)
    learner = PPOLearner(RunSpec("Pendulum-v1", "mlp-8", 1, 256), cfg)
    try:
        learner.start()
        learner.iterate(0)
        params = jax.device_get(learner.state.params)
    finally:
        learner.close()
    np.testing.assert_array_equal(params["critic"]["params"]["head"]["hidden_0"]["kernel"][1:], 0.0)
    assert np.all(params["policy"]["params"]["body"]["hidden_0"]["kernel"] != 0.0)


@pytest.mark.parametrize(("env", "spec", "inputs", "message"), [
    ("Pendulum-v1", "mlp-8", 4, "the critic's inputs must be 1..3 observation entries"),
    ("PongNoFrameskip-v4", "cnn-mlp-512", 10, "reads its conv trunk"),
])
def test_critic_inputs_the_critic_cannot_take_are_refused(env, spec, inputs, message):
    with pytest.raises(ScnError, match=message):
        PPOLearner(RunSpec(env, spec, 1, 1024), PPOConfig(num_steps=64, critic_inputs=inputs))


def test_a_refused_setting_closes_the_envs_the_learner_opened(monkeypatch):
    """The envs open before the settings that need the policy are checked: a refusal closes them."""
    closed, close = [], HostCollector.close
    monkeypatch.setattr(HostCollector, "close", lambda self: (closed.append(self), close(self)))
    with pytest.raises(ScnError, match=r"must be 1\.\.3 observation entries"):
        PPOLearner(RunSpec("Pendulum-v1", "mlp-8", 1, 256),
                   PPOConfig(num_steps=64, critic_inputs=4))
    assert len(closed) == 1
