"""Play one driving episode or Atari game with a trained policy or random actions and save it
(``scn render``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from scn.errors import ScnError


def render_episode(out: str | Path, run_dir: str | Path | None = None, env_id: str | None = None,
                   seed: int = 0, max_steps: int | None = None) -> dict[str, Any]:
    """Write ``out`` (.gif animation or .png strip) of one episode; returns steps/return/outcome.

    With ``run_dir`` the run's deterministic policy drives (its env unless ``env_id`` is given);
    without it, uniformly random actions in ``env_id``.
    """
    import jax

    from scn.envs import family_name, is_jax_env, jax_env_ids, make_jax_env
    from scn.envs.driving.render import render_frame, save_animation

    out = Path(out)
    if out.suffix.lower() not in (".gif", ".png"):
        raise ScnError(f"the output file must end in .gif or .png, got {out.name!r}")
    policy = None
    if run_dir is not None:
        from scn.evaluate import load_run

        policy, config = load_run(run_dir)
        env_id = env_id or config["env_id"]
    if env_id is None:
        raise ScnError("random actions need an env id (scn render --env ENV_ID --random)")
    if family_name(env_id) == "atari":
        return render_atari(out, policy, env_id, seed, max_steps)
    if not is_jax_env(env_id):
        raise ScnError(f"scn render draws the driving envs ({', '.join(jax_env_ids())}) and "
                       f"Atari games (e.g. BreakoutNoFrameskip-v4), not {env_id}")
    if max_steps is not None and max_steps < 1:
        raise ScnError(f"max_steps must be at least 1, got {max_steps}")
    env = make_jax_env(env_id)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state, obs = reset(jax.random.key(seed))
    rng = np.random.default_rng(seed)
    total, outcome, frames = 0.0, "time limit", []
    limit = env.max_steps if max_steps is None else min(max_steps, env.max_steps)
    for t in range(limit):
        frames.append(render_frame(env, state, text=f"t {t * env.dt:4.1f} s  return {total:7.1f}"))
        if policy is None:
            action = rng.uniform(env.action_low, env.action_high, env.act_size)
        else:
            action = policy.act(np.asarray(obs), np.float32(t * env.dt))
        state, obs, reward, done, info = step(state, np.asarray(action, np.float32))
        total += float(reward)
        if bool(done):
            outcome = "crash" if bool(info["crash"]) else "goal" if bool(info["goal"]) else \
                "time limit"
            break
    else:
        if limit < env.max_steps:
            outcome = "stopped"
    frames.append(render_frame(env, state, text=f"{outcome}  return {total:7.1f}"))
    out.parent.mkdir(parents=True, exist_ok=True)
    save_animation(frames, out)
    return {"steps": len(frames) - 1, "return": total, "outcome": outcome}


def render_atari(out: Path, policy: Any, env_id: str, seed: int,
                 max_steps: int | None) -> dict[str, Any]:
    """One whole game (all lives, raw score) of the evaluation stack, every agent step's screen
    (the emulator's 210x160 RGB frame, shown at 15 frames/s: every 4th frame of 60)."""
    from PIL import Image

    from scn.envs.atari import make_atari
    from scn.envs.driving.render import save_animation

    if max_steps is not None and max_steps < 1:
        raise ScnError(f"max_steps must be at least 1, got {max_steps}")
    env = make_atari(env_id, training=False, render_mode="rgb_array")
    rng = np.random.default_rng(seed)
    try:
        obs, _ = env.reset(seed=seed)
        frames, total, outcome, steps = [Image.fromarray(env.render())], 0.0, "stopped", 0
        while max_steps is None or steps < max_steps:
            action = int(rng.integers(env.action_space.n)) if policy is None else \
                int(policy.act(obs))
            obs, reward, terminated, truncated, _ = env.step(action)
            total, steps = total + float(reward), steps + 1
            frames.append(Image.fromarray(env.render()))
            if terminated or truncated:
                outcome = "game over" if terminated else "time limit"
                break
    finally:
        env.close()
    save_animation(frames, out, fps=15.0)
    return {"steps": steps, "return": total, "outcome": outcome}
