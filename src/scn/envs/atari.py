"""Atari with DeepMind's preprocessing as OpenAI Baselines ran it early in 2018 (paper Table 3).

Baselines' ``ppo2/run_atari.py`` trained on ``VecFrameStack(make_atari_env(id, 8, seed), 4)``:
``make_atari`` (``NoopResetEnv(noop_max=30)`` inside ``MaxAndSkipEnv(skip=4)`` on a
``NoFrameskip-v4`` game), a ``Monitor`` (whole-game raw scores), then ``wrap_deepmind``
(``EpisodicLifeEnv``, ``FireResetEnv`` where the game has FIRE, ``WarpFrame`` 84x84 gray,
``ClipRewardEnv``), and 4 frames stacked by ``VecFrameStack`` (zeroed at every done, life losses
included; newest frame last). The wrappers below do the same, one class each, in the Gymnasium
API (``done = terminated or truncated``), in the same order:

* ``NoopReset``: after a game reset, 1..30 (uniform, inclusive) raw frames of NOOP;
* ``MaxAndSkip``: the action repeated 4 frames, rewards summed, the pixel-wise max of the last two
  RGB frames returned;
* ``GameScore``: the raw score and steps of the game, where Baselines' ``Monitor`` was;
* ``EpisodicLife``: a lost life (``lives`` fell and is still positive) ends the episode
  (``terminated``); its ``reset`` then takes one NOOP step instead of resetting the game;
  ``info["game_over"]`` says whether the game itself ended;
* ``FireReset``: FIRE then action 2 after every reset (so after every lost life too), in games
  whose second action is FIRE;
* ``WarpFrame``: RGB -> luma with OpenCV's ``COLOR_RGB2GRAY`` fixed-point weights, then 84x84 by
  area averaging (OpenCV's ``INTER_AREA`` for a shrink; OpenCV itself is not a dependency);
* ``ClipReward``: reward -> its sign, the raw one in ``info["raw_reward"]``;
* ``FrameStack``: the last 4 frames ``[4, 84, 84]`` uint8 (channels first), zeros before the
  first frame of an episode (every reset).

``make_env`` on an Atari id gives the evaluation stack (``WholeGame``: the same dynamics, lost
lives handled inside, raw rewards, one episode per game); the training vector env ``AtariEnvs``
uses the training stack and reports each finished *game* with its raw score (all lives), as
Baselines' ``Monitor`` did, while its dones mark every lost life. ``AtariEnvs`` resumes exactly:
each game is reset from a recorded seed and its actions are replayed.

Difference from 2018: ale-py's ``NoFrameskip-v4`` ids end a game at 108,000 frames (30 minutes
of play, ``truncated``); Gym's 2018 registration ended it by its own step limit instead.
"""

from __future__ import annotations

import json
from functools import cache

import gymnasium as gym
import numpy as np

from scn.envs.ids import base_env_id, split_env_id
from scn.envs.vector import Episode, HostEnvs
from scn.errors import ScnError

# the 60 games Gym listed early in 2018 (the paper's Table 3), as Baselines' ids name them
GAMES: tuple[str, ...] = (
    "air_raid", "alien", "amidar", "assault", "asterix", "asteroids", "atlantis", "bank_heist",
    "battle_zone", "beam_rider", "berzerk", "bowling", "boxing", "breakout", "carnival",
    "centipede", "chopper_command", "crazy_climber", "demon_attack", "double_dunk",
    "elevator_action", "enduro", "fishing_derby", "freeway", "frostbite", "gopher", "gravitar",
    "hero", "ice_hockey", "jamesbond", "journey_escape", "kangaroo", "krull", "kung_fu_master",
    "montezuma_revenge", "ms_pacman", "name_this_game", "phoenix", "pitfall", "pong", "pooyan",
    "private_eye", "qbert", "riverraid", "road_runner", "robotank", "seaquest", "skiing",
    "solaris", "space_invaders", "star_gunner", "tennis", "time_pilot", "tutankham",
    "up_n_down", "venture", "video_pinball", "wizard_of_wor", "yars_revenge", "zaxxon",
)
SUFFIX = "NoFrameskip-v4"
NOOP_MAX, SKIP, SIZE, STACK = 30, 4, 84, 4


def game_id(game: str) -> str:
    """``"space_invaders"`` -> ``"SpaceInvadersNoFrameskip-v4"``."""
    return "".join(p.capitalize() for p in game.split("_")) + SUFFIX


def game_of(env_id: str) -> str:
    """``"SpaceInvadersNoFrameskip-v4"`` -> ``"space_invaders"`` (the report's game names); an
    id's keyword arguments are no part of its game."""
    base = base_env_id(env_id)
    name = base.removesuffix(SUFFIX)
    return next((g for g in GAMES if game_id(g) == base),
                "".join("_" + c.lower() if c.isupper() else c for c in name).lstrip("_"))


def check_atari_id(env_id: str) -> None:
    """A ScnError for an Atari id of no known game, naming the closest games."""
    import difflib

    if env_id in (game_id(g) for g in GAMES) or env_id in gym.registry:
        return
    ids = [game_id(g) for g in GAMES]
    close = difflib.get_close_matches(env_id, ids, n=3, cutoff=0.6)
    hint = f"; did you mean {', '.join(close)}?" if close else \
        f"; the games are {GAMES[0]} ... {GAMES[-1]} as e.g. {game_id('breakout')}"
    raise ScnError(f"unknown Atari game {env_id!r}{hint}")


# -- the wrappers ------------------------------------------------------------------------------
class NoopReset(gym.Wrapper):
    """1..``noop_max`` raw NOOP frames after each reset (drawn from the env's ``np_random``)."""

    def __init__(self, env: gym.Env, noop_max: int = NOOP_MAX):
        super().__init__(env)
        if env.unwrapped.get_action_meanings()[0] != "NOOP":
            raise ScnError(f"{env.spec.id if env.spec else env}: action 0 is not NOOP")
        self.noop_max = noop_max

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        noops = int(self.env.unwrapped.np_random.integers(1, self.noop_max + 1))
        for _ in range(noops):
            obs, _, terminated, truncated, info = self.env.step(0)
            if terminated or truncated:
                obs, info = self.env.reset()
        return obs, info


class MaxAndSkip(gym.Wrapper):
    """Repeat the action ``skip`` frames, sum the rewards, max over the last two frames."""

    def __init__(self, env: gym.Env, skip: int = SKIP):
        super().__init__(env)
        self.skip = skip
        self._buf = np.zeros((2, *env.observation_space.shape), np.uint8)

    def step(self, action):
        total, terminated, truncated, info = 0.0, False, False, {}
        for i in range(self.skip):
            obs, reward, terminated, truncated, info = self.env.step(action)
            if i >= self.skip - 2:
                self._buf[i - (self.skip - 2)] = obs
            total += float(reward)
            if terminated or truncated:  # the frames of a finished game do not matter
                break
        return self._buf.max(axis=0), total, terminated, truncated, info


class GameScore(gym.Wrapper):
    """The raw score and agent steps of the game so far, in ``info["game_score"]`` and
    ``info["game_steps"]``: where Baselines' ``Monitor`` sat (on ``make_atari``'s env), so the
    steps that resets take after a lost life (NOOP, FIRE) count, and the reset's no-ops do not."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.score, self.steps = 0.0, 0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.score, self.steps = 0.0, 0
        return obs, {**info, "game_score": 0.0, "game_steps": 0}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.score += float(reward)
        self.steps += 1
        return obs, reward, terminated, truncated, {**info, "game_score": self.score,
                                                    "game_steps": self.steps}


class EpisodicLife(gym.Wrapper):
    """A lost life ends the episode; the game is reset only when it is over."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.lives, self.was_real_done = 0, True

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.was_real_done = terminated or truncated
        lives = self.env.unwrapped.ale.lives()
        if 0 < lives < self.lives:  # lives == 0 can last a few frames (Qbert) before game over
            terminated = True
        self.lives = lives
        return obs, reward, terminated, truncated, {**info, "game_over": self.was_real_done}

    def reset(self, **kwargs):
        if self.was_real_done:
            obs, info = self.env.reset(**kwargs)
        else:  # a NOOP step to leave the lost-life state
            obs, _, _, _, info = self.env.step(0)
        self.lives = self.env.unwrapped.ale.lives()
        return obs, info


class FireReset(gym.Wrapper):
    """FIRE, then action 2, after every reset (games that wait for FIRE)."""

    def reset(self, **kwargs):
        self.env.reset(**kwargs)
        obs, info = None, {}
        for action in (1, 2):
            obs, _, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                obs, info = self.env.reset(**kwargs)
        return obs, info


@cache
def area_matrix(n_in: int, n_out: int) -> np.ndarray:
    """``[n_out, n_in]`` float32: the share of each input pixel in each output pixel of an area
    resize (OpenCV's ``INTER_AREA`` when shrinking); rows sum to 1."""
    scale = n_in / n_out
    m = np.zeros((n_out, n_in))
    for o in range(n_out):
        lo, hi = o * scale, (o + 1) * scale
        for i in range(int(np.floor(lo)), min(int(np.ceil(hi)), n_in)):
            m[o, i] = min(hi, i + 1) - max(lo, i)
    return (m / scale).astype(np.float32)


@cache
def area_taps(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """``area_matrix`` as taps: ``(index [k, n_out], weight [k, n_out])``, the ``k`` input pixels
    (at most) of each output pixel and their shares (zero-padded)."""
    m = area_matrix(n_in, n_out)
    k = int((m > 0).sum(axis=1).max())
    idx, w = np.zeros((k, n_out), np.intp), np.zeros((k, n_out), np.float32)
    for o in range(n_out):
        nz = np.flatnonzero(m[o])
        idx[:len(nz), o], w[:len(nz), o] = nz, m[o, nz]
    return idx, w


def warp(frame: np.ndarray, size: int = SIZE) -> np.ndarray:
    """RGB ``[H, W, 3]`` uint8 -> gray ``[size, size]`` uint8 (OpenCV's RGB2GRAY, INTER_AREA).

    The area resize is separable and sparse (at most 4 input pixels per output pixel and axis),
    so it runs as a few element-wise passes over taps, not as BLAS matmuls: BLAS's threads,
    beside the emulator and JAX's, made the env step 10x slower on 2 shared cores.
    """
    f = frame.astype(np.int32)
    # cv2.COLOR_RGB2GRAY: (4899 R + 9617 G + 1868 B + 2^13) >> 14, i.e. 0.299 / 0.587 / 0.114
    gray = ((f[..., 0] * 4899 + f[..., 1] * 9617 + f[..., 2] * 1868 + 8192) >> 14).astype(
        np.float32)
    (ri, rw), (ci, cw) = area_taps(frame.shape[0], size), area_taps(frame.shape[1], size)
    rows = sum(rw[k][:, None] * gray[ri[k]] for k in range(len(ri)))  # [size, W]
    out = sum(rows[:, ci[k]] * cw[k] for k in range(len(ci)))  # [size, size]
    return np.rint(out).astype(np.uint8)


class WarpFrame(gym.ObservationWrapper):
    """84x84 grayscale frames ``[84, 84]`` uint8."""

    def __init__(self, env: gym.Env, size: int = SIZE):
        super().__init__(env)
        self.size = size
        self.observation_space = gym.spaces.Box(0, 255, (size, size), np.uint8)

    def observation(self, observation):
        return warp(observation, self.size)


class ClipReward(gym.Wrapper):
    """Reward -> its sign; the raw reward in ``info["raw_reward"]``."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(np.sign(reward)), terminated, truncated, {**info, "raw_reward": reward}


class FrameStack(gym.Wrapper):
    """The last ``k`` frames ``[k, H, W]``, newest last; zeros before an episode's first frame.

    Channels first (Baselines stacked on the last axis; the Nature CNN computes the same either
    way, ``scn.policies.NatureCNN``): shifting whole frames is a contiguous copy.
    """

    def __init__(self, env: gym.Env, k: int = STACK):
        super().__init__(env)
        h, w = env.observation_space.shape
        self.observation_space = gym.spaces.Box(0, 255, (k, h, w), np.uint8)
        self._stack = np.zeros((k, h, w), np.uint8)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._stack[:] = 0
        self._stack[-1] = obs
        return self._stack.copy(), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._stack[:-1] = self._stack[1:]
        self._stack[-1] = obs
        return self._stack.copy(), reward, terminated, truncated, info


class WholeGame(gym.Wrapper):
    """Evaluation: the training stack's dynamics, one episode per game, raw points.

    A lost life ends no episode here: the life reset of the training stack (NOOP, FIRE, the frame
    stack zeroed) runs inside the step, so a policy meets exactly the states it was trained on.
    The reward is the raw score gained since the last step (``GameScore``: reset steps included).
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._score = 0.0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._score = 0.0
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        if (terminated or truncated) and not info["game_over"]:
            obs, info = self.env.reset()  # a lost life
            terminated = truncated = False
        reward, self._score = info["game_score"] - self._score, info["game_score"]
        return obs, reward, terminated, truncated, info


def has_fire(env: gym.Env) -> bool:
    return "FIRE" in env.unwrapped.get_action_meanings()


def wrap_deepmind(env: gym.Env, training: bool) -> gym.Env:
    """Baselines' ``make_atari`` + ``Monitor`` + ``wrap_deepmind`` + 4-frame stack on a
    NoFrameskip env.

    ``training=False`` (evaluation, ``make_env``): the same stack without reward clipping, inside
    ``WholeGame``, so an episode is a whole game scored in raw points.
    """
    env = EpisodicLife(GameScore(MaxAndSkip(NoopReset(env))))
    if has_fire(env):
        env = FireReset(env)
    env = WarpFrame(env)
    if training:
        return FrameStack(ClipReward(env))
    return WholeGame(FrameStack(env))


def make_atari(env_id: str, training: bool = True, **kwargs) -> gym.Env:
    """The preprocessed game: the training stack, or (``training=False``) the evaluation one."""
    from scn.envs.make import check_env_id

    check_env_id(env_id)
    base, own = split_env_id(env_id)
    return wrap_deepmind(gym.make(base, **own, **kwargs), training)


# -- the training vector env -------------------------------------------------------------------
class AtariEnvs(HostEnvs):
    """``num_envs`` training stacks stepped in a loop; dones at every lost life, episodes = games.

    Each game is reset from a seed drawn from our own generator, and the actions since that reset
    (every life of the game) are recorded, so ``load_state_dict`` rebuilds the envs (frame stacks
    included) by replaying them: a resumed run continues bit for bit.
    """

    def __init__(self, env_id: str, num_envs: int, seed: int):
        self.envs = [make_atari(env_id, training=True) for _ in range(num_envs)]
        self.num_envs = num_envs
        self.observation_space = self.envs[0].observation_space
        self.action_space = self.envs[0].action_space
        self.dt = 1.0
        self._rng = np.random.default_rng(seed)
        self._seeds = [0] * num_envs
        self._actions: list[list[int]] = [[] for _ in range(num_envs)]
        self._returns = [0.0] * num_envs  # raw score of the game so far (GameScore)
        self._lengths = [0] * num_envs  # agent steps of the game so far, life resets included
        self._out = (np.zeros((num_envs, *self.observation_space.shape), np.uint8),
                     np.zeros(num_envs), np.zeros(num_envs, bool))

    def _new_game(self, i: int) -> np.ndarray:
        self._seeds[i] = int(self._rng.integers(2**31))
        self._actions[i] = []
        self._returns[i], self._lengths[i] = 0.0, 0
        return self.envs[i].reset(seed=self._seeds[i])[0]

    def reset(self) -> np.ndarray:
        return np.stack([self._new_game(i) for i in range(self.num_envs)])

    def _step_one(self, i: int, action: int):
        o, r, terminated, truncated, info = self.envs[i].step(action)
        self._actions[i].append(action)
        self._returns[i], self._lengths[i] = info["game_score"], info["game_steps"]
        return o, r, terminated or truncated, info["game_over"], truncated and not terminated

    def step(self, actions):
        obs, rewards, dones = self._out
        episodes = []
        for i in range(self.num_envs):
            o, r, done, game_over, cut = self._step_one(i, int(actions[i]))
            rewards[i], dones[i] = r, done
            if game_over:
                episodes.append(Episode(i, self._returns[i], self._lengths[i], cut,
                                        o.copy() if cut else None))
                o = self._new_game(i)
            elif done:  # a lost life: EpisodicLife's reset (NOOP, FIRE), the stack zeroed
                o = self.envs[i].reset()[0]
            obs[i] = o
        return obs, rewards, dones, episodes

    def state_dict(self):
        return {"rng": json.dumps(self._rng.bit_generator.state), "seeds": list(self._seeds),
                "actions": [np.asarray(a, np.int64) for a in self._actions]}

    def load_state_dict(self, state):
        self._rng.bit_generator.state = json.loads(state["rng"])
        obs = []
        for i, env in enumerate(self.envs):
            self._seeds[i] = int(state["seeds"][i])
            o = env.reset(seed=self._seeds[i])[0]
            actions = [int(a) for a in state["actions"][i]]
            self._actions[i], self._returns[i], self._lengths[i] = [], 0.0, 0
            for action in actions:  # replay the game in progress, lost lives included
                o, _, done, game_over, _ = self._step_one(i, action)
                if game_over:
                    raise ScnError("replaying the checkpointed game ended it early: the emulator "
                                   "is not deterministic here, cannot resume exactly")
                if done:
                    o = env.reset()[0]
            obs.append(o)
        return np.stack(obs)

    def close(self):
        for env in self.envs:
            env.close()
