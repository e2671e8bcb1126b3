"""DeepMind's Atari preprocessing (scn.envs.atari) behaves as Baselines' wrappers of early 2018."""

import gymnasium as gym
import numpy as np
import pytest

from scn.envs.atari import (
    GAMES,
    AtariEnvs,
    ClipReward,
    EpisodicLife,
    FireReset,
    FrameStack,
    MaxAndSkip,
    NoopReset,
    area_matrix,
    game_id,
    game_of,
    warp,
    wrap_deepmind,
)


class _ALE:
    def __init__(self, env):
        self.env = env

    def lives(self):
        return self.env.lives


class FakeGame(gym.Env):
    """A scripted game: frame ``n`` is filled with ``n % 256``; ``life_every`` frames cost a life;
    ``reward_at`` maps a frame number to its reward; every action is recorded with its kind."""

    observation_space = gym.spaces.Box(0, 255, (6, 4, 3), np.uint8)
    action_space = gym.spaces.Discrete(4)

    def __init__(self, lives=3, life_every=10**9, reward_at=None, fire=True):
        self.start_lives, self.life_every = lives, life_every
        self.reward_at = reward_at or {}
        self.meanings = ["NOOP", "FIRE", "RIGHT", "LEFT"] if fire else ["NOOP", "UP", "DOWN"]
        self.ale = _ALE(self)
        self.log: list = []
        self.frame = 0

    def get_action_meanings(self):
        return self.meanings

    def _obs(self):
        return np.full((6, 4, 3), self.frame % 256, np.uint8)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.frame, self.lives = 0, self.start_lives
        self.log.append(("reset", seed))
        return self._obs(), {}

    def step(self, action):
        self.frame += 1
        self.log.append(("step", int(action)))
        if self.frame % self.life_every == 0:
            self.lives -= 1
        return self._obs(), float(self.reward_at.get(self.frame, 0.0)), self.lives == 0, False, {}


def test_noop_reset_takes_1_to_30_noops():
    game = FakeGame()
    env = NoopReset(game)
    counts = []
    for seed in range(400):
        env.reset(seed=seed)
        counts.append(game.frame)
        assert all(a == ("step", 0) for a in game.log[-game.frame:])
    assert min(counts) == 1 and max(counts) == 30
    assert len(set(counts)) == 30


def test_max_and_skip_repeats_sums_and_maxes_the_last_two_frames():
    game = FakeGame(reward_at={2: 1.0, 3: 2.0, 9: 5.0})
    env = MaxAndSkip(game)
    env.reset()
    obs, reward, *_ = env.step(3)
    assert game.log[1:] == [("step", 3)] * 4
    assert reward == 3.0 and obs.shape == (6, 4, 3)
    assert (obs == 4).all()  # max of frames 3 and 4
    game.frame = 253  # the next frames are 254, 255, 0, 1: the max (255) is not the last frame
    obs, *_ = env.step(0)
    assert (obs == 1).all()  # frames 3 and 4 of this step are 0 and 1


def test_max_over_last_two_frames_is_pixelwise():
    game = FakeGame()
    env = MaxAndSkip(game)
    env.reset()
    frames = iter([np.full((6, 4, 3), v, np.uint8) for v in (9, 9, 7, 3)])
    game._obs = lambda: next(frames)
    obs, *_ = env.step(0)
    assert (obs == 7).all()  # max(frame 3 = 7, frame 4 = 3), not frame 1 or 2


def test_episodic_life_ends_the_episode_at_a_lost_life_and_resets_only_at_game_over():
    game = FakeGame(lives=2, life_every=8)
    env = EpisodicLife(MaxAndSkip(game))
    env.reset(seed=1)
    _, _, terminated, _, info = env.step(2)
    assert not terminated and not info["game_over"]
    _, _, terminated, _, info = env.step(2)  # frame 8: a life lost, the game goes on
    assert terminated and not info["game_over"]
    resets = sum(1 for kind, _ in game.log if kind == "reset")
    env.reset()
    assert sum(1 for kind, _ in game.log if kind == "reset") == resets  # no game reset
    assert game.log[-4:] == [("step", 0)] * 4  # one NOOP agent step instead
    for _ in range(2):
        _, _, terminated, _, info = env.step(2)
    assert terminated and info["game_over"]  # lives 0: the game is over
    env.reset(seed=2)
    assert game.log[-1] == ("reset", 2)


def test_fire_reset_presses_fire_then_action_2_after_every_reset():
    game = FakeGame(lives=3, life_every=100)
    env = wrap_deepmind(game, training=True)
    assert isinstance(env.env.env.env, FireReset)  # FrameStack(ClipReward(WarpFrame(.)))
    env.reset(seed=0)
    noops = game.frame - 8
    assert game.log[1:1 + noops] == [("step", 0)] * noops
    assert game.log[-8:] == [("step", 1)] * 4 + [("step", 2)] * 4
    while True:
        *_, terminated, _, info = env.step(3)
        if terminated:
            break
    assert not info["game_over"]
    env.reset()  # after a lost life: NOOP step, then FIRE and 2
    assert game.log[-12:] == [("step", 0)] * 4 + [("step", 1)] * 4 + [("step", 2)] * 4
    no_fire = wrap_deepmind(FakeGame(fire=False), training=True)
    assert not any(isinstance(w, FireReset) for w in _chain(no_fire))


def _chain(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


def test_clip_reward_keeps_the_sign_and_reports_the_raw_reward():
    game = FakeGame(reward_at={1: 7.0, 2: -3.0})
    env = ClipReward(game)
    env.reset()
    assert env.step(0)[1] == 1.0 and env.step(0)[1] == -1.0
    *_, info = env.step(0)
    assert env.step(0)[1] == 0.0 and info["raw_reward"] == 0.0
    game.reset()
    assert env.step(0)[4]["raw_reward"] == 7.0


def test_frame_stack_puts_the_newest_frame_last_and_zeroes_at_reset():
    game = FakeGame()
    env = FrameStack(gym.wrappers.TransformObservation(
        game, lambda o: o[..., 0], gym.spaces.Box(0, 255, (6, 4), np.uint8)))
    obs, _ = env.reset()
    assert obs.shape == (4, 6, 4) and list(obs[:, 0, 0]) == [0, 0, 0, 0]
    for _ in range(5):
        obs, *_ = env.step(0)
    assert list(obs[:, 0, 0]) == [2, 3, 4, 5] and (obs[-1] == 5).all()
    obs, _ = env.reset()
    assert list(obs[:, 0, 0]) == [0, 0, 0, 0]
    obs, *_ = env.step(0)
    assert list(obs[:, 0, 0]) == [0, 0, 0, 1]


def test_warp_is_opencv_luma_and_area_shrink():
    frame = np.zeros((210, 160, 3), np.uint8)
    frame[..., 0], frame[..., 1], frame[..., 2] = 200, 100, 50
    out = warp(frame)
    assert out.shape == (84, 84) and out.dtype == np.uint8
    assert (out == round(0.299 * 200 + 0.587 * 100 + 0.114 * 50)).all()
    for n_in in (210, 160):
        m = area_matrix(n_in, 84)
        np.testing.assert_allclose(m.sum(axis=1), 1.0, rtol=1e-6)
        np.testing.assert_allclose(m.sum(axis=0), 84 / n_in, rtol=1e-5)
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (210, 160, 3)).astype(np.uint8)
    f = noise.astype(np.int64)
    gray = ((f[..., 0] * 4899 + f[..., 1] * 9617 + f[..., 2] * 1868 + 8192) >> 14)
    dense = area_matrix(210, 84).astype(np.float64) @ gray @ area_matrix(160, 84).T
    assert np.abs(warp(noise).astype(int) - np.rint(dense)).max() <= 1  # taps = the matrix
    stripes = np.zeros((210, 160, 3), np.uint8)
    stripes[:105] = 255  # top half white: rows 0..41 white, 42..83 black
    out = warp(stripes)
    assert (out[:42] == 255).all() and (out[42:] == 0).all()


def test_game_score_and_the_evaluation_stack_play_whole_games():
    """Evaluation: lost lives are reset inside (NOOP, FIRE, 2 as in training), one episode per
    game, rewards raw and including those of the life-reset steps (Baselines' Monitor)."""
    game = FakeGame(lives=2, life_every=100, reward_at={50: 7.0, 101: 3.0})
    env = wrap_deepmind(game, training=False)
    env.reset(seed=0)
    total, steps, terminated = 0.0, 0, False
    while not terminated:
        _, reward, terminated, truncated, info = env.step(3)
        total, steps = total + reward, steps + 1
        assert not truncated
    # frame 101 (+3) falls in the life reset's NOOP step, not in a step of the policy
    assert total == 10.0 == info["game_score"] and info["game_over"]
    # FIRE and 2 after the game reset, NOOP, FIRE and 2 after the lost life: Monitor saw them
    assert info["game_steps"] == steps + 2 + 3
    assert ("step", 1) in game.log[-(4 * steps):]


def test_the_sixty_games_are_registered_noframeskip_v4_ids():
    assert len(GAMES) == 60 and game_id("up_n_down") == "UpNDownNoFrameskip-v4"
    assert game_of("MontezumaRevengeNoFrameskip-v4") == "montezuma_revenge"
    assert all(game_of(game_id(g)) == g for g in GAMES)


def test_atari_envs_report_whole_games_and_resume_exactly():
    pytest.importorskip("ale_py")
    envs = AtariEnvs("PongNoFrameskip-v4", 1, seed=3)
    assert envs.observation_space.shape == (4, 84, 84)
    envs.reset()
    rng = np.random.default_rng(0)
    actions = rng.integers(0, envs.action_space.n, size=(60, 1))
    for a in actions[:30]:
        envs.step(a)
    state = envs.state_dict()
    after = [envs.step(a)[0].copy() for a in actions[30:]]
    other = AtariEnvs("PongNoFrameskip-v4", 1, seed=99)
    other.load_state_dict(state)
    again = [other.step(a)[0].copy() for a in actions[30:]]
    for x, y in zip(after, again, strict=True):
        np.testing.assert_array_equal(x, y)
    assert other._lengths == envs._lengths
    envs.close()
    other.close()


def test_atari_envs_dones_at_lost_lives_episode_at_game_over():
    """Breakout with a scripted FIRE-less policy: 5 lives lost (5 dones), one game of raw
    score equal to the summed raw rewards."""
    pytest.importorskip("ale_py")
    envs = AtariEnvs("BreakoutNoFrameskip-v4", 1, seed=0)
    envs.reset()
    dones, episodes, clipped = 0, [], 0.0
    for _ in range(3000):
        _, r, d, eps = envs.step(np.array([0]))  # NOOP: FireReset launches each ball
        dones += int(d[0])
        clipped += r[0]
        episodes += eps
        if eps:
            break
    assert len(episodes) == 1 and dones == 5
    assert episodes[0].ret >= clipped >= 0
    envs.close()
