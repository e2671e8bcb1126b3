"""How far one ES perturbation moves each policy's actions at its initial parameters.

Usage: python scripts/es_perturbation_scale.py ENV_ID POLICY [POLICY ...]
       [--seed 1] [--members 30] [--sigma 0.1] [--steps 200]

For each policy: ``theta_0`` is the run's initial parameter vector for ``--seed`` (as ``scn train
--algo es --seed N`` draws it), and every episode starts from reset seed ``--seed`` and lasts at
most ``--steps`` steps, its observations normalised as in generation 1 (ES's normaliser at its
start: mean 0, variance 1, ``ESConfig``'s clip and variance floor). For ``--members`` perturbations
``theta_0 + sigma eps`` it prints the RMS of the action change (perturbed minus unperturbed action,
all coordinates) on the states of ``theta_0``'s own episode, the fraction of perturbed action
coordinates there outside the action space's bounds (which the env clips), the unperturbed actions'
RMS; then, along each member's own episode, its mean length (at most ``--steps``) and the RMS action
change on the states it reaches, per window of steps (``WINDOWS``). A markdown table, one row per
policy.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from scn.envs import make_env
from scn.errors import ScnError
from scn.policies import FlatLayout, make_policy, numpy_forward, ravel
from scn.trainers.es import ESConfig
from scn.trainers.evaluators import ObsNormalizer, perturbation

WINDOWS = ((0, 25), (25, 50), (50, 100), (100, 200))  # steps of a member's own episode


def states(env_id: str, forward, dt: float, seed: int, steps: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised observations ``[T, obs]``, times ``[T]`` and outputs ``[T, act]`` (before the
    env's clip) of ``forward``'s episode."""
    env = make_env(env_id)
    cfg, shape = ESConfig(), env.observation_space.shape
    normalize = ObsNormalizer.of(np.zeros(shape), np.ones(shape), cfg.obs_clip, cfg.obs_min_var)
    low, high = env.action_space.low, env.action_space.high
    obs, _ = env.reset(seed=seed)
    xs, ts, outs = [], [], []
    for t in range(steps):
        xs.append(normalize(np.asarray(obs, np.float64)).astype(np.float32))
        ts.append(np.float32(t * dt))
        outs.append(forward(xs[-1][None], np.array([ts[-1]]))[0])
        obs, _, terminated, truncated, _ = env.step(np.clip(outs[-1], low, high))
        if terminated or truncated:
            break
    env.close()
    return np.stack(xs), np.array(ts), np.stack(outs)


def spaces(env_id: str):
    """The env's observation and action spaces."""
    env = make_env(env_id)
    env.close()
    return env.observation_space, env.action_space


def measure(env_id: str, label: str, seed: int = 1, members: int = 30, sigma: float = 0.1,
            steps: int = 200) -> dict[str, float]:
    """The numbers of one table row (see the module docstring)."""
    env = make_env(env_id)
    env.close()
    policy = make_policy(label, "es", env.observation_space, env.action_space)
    low, high = env.action_space.low, env.action_space.high
    dt = float(getattr(env.unwrapped, "dt", 1.0))
    layout = FlatLayout(policy)
    flat, _ = ravel(policy.init(jax.random.key(seed)))
    theta = np.asarray(flat, np.float32)
    base = numpy_forward(policy, layout.stacked(theta[None]), stacked=True)
    xs, ts, a0 = states(env_id, base, dt, seed, steps)
    rng = np.random.default_rng(seed)
    thetas = np.stack([theta + np.float32(sigma) * perturbation(s, theta.size)
                       for s in rng.integers(2**31, size=members)])
    forward = numpy_forward(policy, layout.stacked(thetas), stacked=True)
    moved = np.stack([forward(np.broadcast_to(x, (len(thetas), x.size)),
                              np.full(len(thetas), t, np.float32))
                      for x, t in zip(xs, ts, strict=True)])  # [T, members, act]
    change = np.sqrt(np.mean((moved - a0[:, None]) ** 2))
    outside = np.mean((moved < low) | (moved > high))
    out = {"params": theta.size, "states": len(xs), "change": float(change),
           "outside": float(outside), "unperturbed": float(np.sqrt(np.mean(a0 ** 2)))}
    # along each member's own episode: the change on the states that member reaches
    sq = {w: [] for w in WINDOWS}
    lengths = []
    for member in thetas:
        own = numpy_forward(policy, layout.stacked(member[None]), stacked=True)
        ys, us, moved_own = states(env_id, own, dt, seed, steps)
        lengths.append(len(ys))
        d2 = np.mean((moved_own - base(ys, us)) ** 2, axis=1)  # [T]
        for lo, hi in WINDOWS:
            sq[(lo, hi)] += list(d2[lo:hi])
    out["length"] = float(np.mean(lengths))
    out |= {f"own {lo}-{hi}": float(np.sqrt(np.mean(v))) if v else float("nan")
            for (lo, hi), v in sq.items()}
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("env_id")
    p.add_argument("policies", nargs="+")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--members", type=int, default=30)
    p.add_argument("--sigma", type=float, default=0.1)
    p.add_argument("--steps", type=int, default=200)
    args = p.parse_args(argv)
    try:
        for label in args.policies:
            make_policy(label, "es", *spaces(args.env_id))
    except ScnError as e:
        p.error(str(e))  # one line, exit 2, before anything runs
    print(f"sigma {args.sigma}, {args.members} perturbations, seed {args.seed}")
    windows = [f"{lo}-{hi}" for lo, hi in WINDOWS]
    print("| env | policy | params | RMS action change on theta_0's states | perturbed actions "
          "outside the bounds | RMS unperturbed action | members' episode steps | RMS action "
          f"change on the member's own states, steps {' / '.join(windows)} |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for label in args.policies:
        m = measure(args.env_id, label, args.seed, args.members, args.sigma, args.steps)
        own = " / ".join(f"{m[f'own {w}']:.2f}" for w in windows)
        print(f"| {args.env_id} | {label} | {m['params']} | {m['change']:.3f} "
              f"| {m['outside']:.1%} | {m['unperturbed']:.4f} | {m['length']:.0f} | {own} |",
              flush=True)


if __name__ == "__main__":
    main()
