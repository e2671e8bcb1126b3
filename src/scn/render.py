"""Play one driving episode with a trained policy or random actions and save it (``scn render``)."""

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

    from scn.envs import is_jax_env, jax_env_ids, make_jax_env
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
    if not is_jax_env(env_id):
        raise ScnError(f"scn render draws the driving envs ({', '.join(jax_env_ids())}), "
                       f"not {env_id}")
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
