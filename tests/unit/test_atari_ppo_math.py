"""PPO's Atari critic: the value head on the policy's own Nature-CNN trunk, and clip annealing."""

import jax
import jax.numpy as jnp
import numpy as np

from scn.policies import ActionSpace, make_policy, make_value_head
from scn.trainers.ppo import ATARI_PPO, PPOConfig, ppo_loss, shared_forward

OBS = (84, 84, 4)


def setup(spec):
    policy = make_policy(spec, "ppo", OBS, ActionSpace("discrete", 4))
    head = make_value_head(policy.spec)
    pi = policy.init(jax.random.key(0))
    _, conv, hidden = policy.apply_features(pi, jnp.zeros((1, *OBS), jnp.uint8))
    return policy, head, {"policy": pi, "critic": head.init(jax.random.key(1), conv, hidden)}


def batch(n=4):
    rng = np.random.default_rng(0)
    return {"obs": jnp.asarray(rng.integers(0, 256, (n, *OBS)), jnp.uint8),
            "times": jnp.zeros(n), "actions": jnp.asarray(rng.integers(0, 4, n)),
            "logp": jnp.full(n, -np.log(4.0)), "values": jnp.zeros(n),
            "advantages": jnp.asarray(rng.standard_normal(n), jnp.float32),
            "returns": jnp.asarray(rng.standard_normal(n), jnp.float32)}


def test_value_heads_share_the_trunk():
    _, _, scn = setup("cnn-scn-8")
    _, _, mlp = setup("cnn-mlp-512")
    # no trunk of the critic's own: only a head on the policy's features
    assert set(scn["critic"]["params"]) == {"head"} == set(mlp["critic"]["params"])
    assert scn["critic"]["params"]["head"]["hidden_0"]["kernel"].shape == (3136, 512)
    # cnn-mlp-512 is Baselines' CnnPolicy: the value is linear on the shared fc 512
    assert mlp["critic"]["params"]["head"]["kernel"].shape == (512, 1)


def test_value_loss_trains_the_shared_trunk():
    policy, head, params = setup("cnn-scn-8")
    cfg = PPOConfig(ent_coef=0.0, vf_coef=1.0)
    mb = batch()

    def value_only(p):  # the loss with the policy term removed: advantages 0
        return ppo_loss(p, {**mb, "advantages": jnp.zeros(4)}, policy, head,
                        PPOConfig(ent_coef=0.0, vf_coef=1.0, norm_adv=False))[0]

    grads = jax.grad(value_only)(params)
    trunk = grads["policy"]["params"]["trunk"]
    assert float(jnp.abs(trunk["conv_0"]["kernel"]).sum()) > 0
    # and one trunk pass gives both outputs the loss uses
    dist, value = shared_forward(params, mb["obs"], mb["times"], policy, head)
    assert dist.logits.shape == (4, 4) and value.shape == (4,)
    assert ppo_loss(params, mb, policy, head, cfg)[0].shape == ()


def test_clip_range_argument_replaces_the_configured_one():
    policy, head, params = setup("cnn-mlp-8")
    mb = batch()
    mb["logp"] = mb["logp"] - 0.3  # ratios of e^0.3 = 1.35: clipped at 0.1, not at 0.5
    _, m_cfg = ppo_loss(params, mb, policy, head, ATARI_PPO)
    _, m_wide = ppo_loss(params, mb, policy, head, ATARI_PPO, clip_coef=0.5)
    assert float(m_cfg["losses/clipfrac"]) == 1.0 and float(m_wide["losses/clipfrac"]) == 0.0
    assert ATARI_PPO.anneal_clip and not PPOConfig().anneal_clip
