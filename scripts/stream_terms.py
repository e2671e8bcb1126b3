"""How large each part of a trained SCN's action is on the states its own policy visits.

Usage: python scripts/stream_terms.py ENV_ID POLICY_FILE [POLICY_FILE ...] [--split 27]
       [--episodes 5] [--seed 100]

Plays ``--episodes`` deterministic episodes of each ``policy.scn`` (reset seeds ``--seed``,
``--seed+1``, ...; the action is the policy's output clipped to the action space, as training and
``scn eval`` send it). For an SCN, splits its raw output ``u_n(s) + K s + b`` (``s`` the normalised,
clipped observation) into the nonlinear stream ``u_n(s)``, the linear stream's part from the
observation entries before ``--split`` (``K[:split] s[:split]``), its part from the entries from
``--split`` on (``K[split:] s[split:]``: on Ant-v5, with 27, the 78 contact forces; 0 where
``--split`` is the observation's size) and the bias ``b``. Prints, per policy file, the root mean
square of each part over every step and action entry (the actions' bounds are +-1 on the MuJoCo
tasks but Humanoid's +-0.4), how often an entry from ``--split`` on sits at the normaliser's clip,
and the mean return of the same episodes (same reset seeds) played with ``K[split:]`` set to 0. For
any policy (SCN, MLP, Linear): the mean return, the share of its raw output's entries outside the
action space's bounds on the states it visits, the mean L1 norm of its input there (the normalised
observation: how far one step of size ``d`` on every entry of a column of ``K`` moves that action
entry, ``d`` times it, at most), and the mean return of the same episodes played with the entries
from ``--split`` on held at the normaliser's running mean (normalised to 0: the whole network stops
seeing them move). A policy that reads ``[obs, previous obs]`` (ACKTR's continuous variant) has both
halves split at ``--split``: ``K[split:]`` stands for the rows of the late entries of both. A
markdown table, one row per policy file."""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from scn.envs import make_env
from scn.errors import ScnError
from scn.policies.inference import InferencePolicy, numpy_forward
from scn.policies.layout import Affine, Layers, read_layers, to_params
from scn.policies.params import load_policy

PARTS = ("u_n(s)", "K s (entries before split)", "K s (entries from split)", "b", "raw output")


def measure(env_id: str, path: str, split: int, episodes: int = 5, seed: int = 100) -> dict:
    """Mean returns as trained and without the late entries; for SCNs the parts' RMS too."""
    player = load_policy(path)
    if player.obs_norm is None:
        raise ScnError(f"{path}: only policies with an observation normaliser")
    mean = np.asarray(player.obs_norm.mean, np.float32).ravel()
    size = mean.size
    if not 0 < split <= size:
        raise ScnError(f"--split {split} is outside the observation (1..{size})")
    states, starts, returns = _play(env_id, player, player.act, episodes, seed)

    def late_entries_at_mean(obs):  # normalised to 0: the network does not see them move
        return player.act(np.concatenate([obs[..., :split], mean[split:]], axis=-1))

    x = _inputs(player, np.asarray(states), starts)
    forward = numpy_forward(player.policy, player.params)
    raw = forward(x, None, "full")
    action = player.policy.action
    outside = (raw < np.asarray(action.low)) | (raw > np.asarray(action.high))
    out = {"steps": len(states), "return": float(np.mean(returns)), "rms": None, "at_clip": None,
           "outside": float(np.mean(outside)), "l1": float(np.mean(np.abs(x).sum(axis=1))),
           "return_at_mean": float(np.mean(
               _play(env_id, player, late_entries_at_mean, episodes, seed)[2])),
           "return_without_k": None}
    layers = read_layers(player.policy, player.params)
    if layers.linear is None or layers.mlp is None:  # not an SCN: no streams to split
        return out
    kernel, bias = layers.linear.kernel, layers.linear.bias
    late = np.arange(x.shape[1]) % size >= split  # both halves of an ACKTR [obs, previous obs]
    parts = [forward(x, None, "nonlinear"), x[:, ~late] @ kernel[~late],
             x[:, late] @ kernel[late], np.broadcast_to(bias, (len(x), bias.size)), raw]
    out["rms"] = [float(np.sqrt(np.mean(np.square(p)))) for p in parts]
    without = InferencePolicy(player.policy, _without_rows(player, layers, late), player.obs_norm,
                              player.obs_clip, player.obs_min_var, player.prev_obs)
    out["return_without_k"] = float(np.mean(_play(env_id, without, without.act, episodes, seed)[2]))
    at_clip = np.abs(x[:, late]) >= player.obs_clip - 1e-6
    out["at_clip"] = float(np.mean(at_clip)) if at_clip.size else None
    return out


def _inputs(player, obs: np.ndarray, starts: list[int]) -> np.ndarray:
    """The network's inputs on the observations met: normalised and clipped, and for a policy
    that reads ``[obs, previous obs]`` the previous one beside each (zeros at an episode's
    start), as ``InferencePolicy.raw`` builds them."""
    s = player.obs_norm.normalize(obs, player.obs_clip,
                                  min_var=player.obs_min_var or 0.0).astype(np.float32)
    if not player.prev_obs:
        return s
    prev = np.concatenate([np.zeros_like(s[:1]), s[:-1]])
    prev[starts] = 0.0
    return np.concatenate([s, prev], axis=1)


def _without_rows(player, layers: Layers, rows: np.ndarray):
    """The policy's params with the rows ``rows`` of its linear stream's kernel ``K`` set to 0."""
    kernel = np.where(rows[:, None], 0.0, layers.linear.kernel).astype(np.float32)
    linear = Affine(kernel, layers.linear.bias)
    return to_params(player.policy, dataclasses.replace(layers, linear=linear))


def _play(env_id: str, player, act, episodes: int, seed: int
          ) -> tuple[list, list[int], list[float]]:
    """The observations met, the index where each episode begins, and the return of each of
    ``episodes`` deterministic episodes of ``act`` (``player`` is reset at each start)."""
    env = make_env(env_id)
    states, starts, returns = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        player.reset()
        starts.append(len(states))
        total, done = 0.0, False
        while not done:
            states.append(obs)
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return states, starts, returns


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("env_id")
    p.add_argument("policy_files", nargs="+")
    p.add_argument("--split", type=int, default=27)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=100)
    args = p.parse_args(argv)
    try:
        rows = [(path, measure(args.env_id, path, args.split, args.episodes, args.seed))
                for path in args.policy_files]
    except (ScnError, OSError) as e:
        p.error(str(e))
    sys.stdout.write("| policy file | steps | return | " + " | ".join(PARTS)
                     + " | raw output outside the bounds | L1 norm of the input"
                     + " | entries from split at the clip"
                     + " | return with K[split:] = 0"
                     + " | return with the entries from split at their mean |\n")
    sys.stdout.write("| --- " + "| ---: " * (len(PARTS) + 7) + "|\n")
    for path, m in rows:
        cells = [str(m["steps"]), f"{m['return']:.0f}"]
        cells += ["-"] * len(PARTS) if m["rms"] is None else [f"{v:.3f}" for v in m["rms"]]
        cells += [f"{100 * m['outside']:.1f}%", f"{m['l1']:.0f}"]
        cells.append("-" if m["at_clip"] is None else f"{100 * m['at_clip']:.1f}%")
        cells.append("-" if m["return_without_k"] is None else f"{m['return_without_k']:.0f}")
        cells.append(f"{m['return_at_mean']:.0f}")
        sys.stdout.write(f"| {path} | " + " | ".join(cells) + " |\n")

if __name__ == "__main__":
    main()
