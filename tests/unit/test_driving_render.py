"""Top-down rendering: the ego is blue, traffic red, at their places; GIF and PNG strips."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from scn.envs.driving import make_driving_env, take_env
from scn.envs.driving.render import EGO, TRAFFIC, render_frame, save_animation, world_to_pixel
from scn.errors import ScnError


def _colour_near(img: Image.Image, xy, colour, radius=2, tol=40) -> bool:
    a = np.asarray(img).astype(int)
    x, y = (round(float(v)) for v in xy)
    patch = a[max(y - radius, 0): y + radius + 1, max(x - radius, 0): x + radius + 1]
    return bool((np.abs(patch - np.array(colour)).sum(-1) < tol).any())


@pytest.mark.parametrize("name", ["left_turn", "merge"])
def test_frame_shows_ego_blue_and_traffic_red_where_they_are(name):
    env = make_driving_env(name)
    state, _ = jax.jit(env.reset)(jax.random.key(3))
    # put traffic car 0 just ahead of the ego so that it is in the frame
    hw = 0.5 * env.config.wheelbase
    ex, ey = state.ego_x + hw * state.ego_cos, state.ego_y + hw * state.ego_sin
    cx, cy = ex + 10.0 * state.ego_cos, ey + 10.0 * state.ego_sin
    state = state._replace(x=state.x.at[0].set(cx - hw * state.cos[0]),
                           y=state.y.at[0].set(cy - hw * state.sin[0]))
    img = render_frame(env, state, size=(320, 240))
    assert img.mode == "RGB" and img.size == (320, 240)
    (epx, epy), (tpx, tpy) = world_to_pixel(env, state, [[ex, ey], [cx, cy]], (320, 240))
    assert 0 <= epx < 320 and 0 <= epy < 240
    assert _colour_near(img, (epx, epy), EGO)
    assert _colour_near(img, (tpx, tpy), TRAFFIC)
    assert not _colour_near(img, (epx, epy), TRAFFIC)
    a = np.asarray(img).astype(int)
    blue = (np.abs(a - np.array(EGO)).sum(-1) < 40).sum()
    assert 20 < blue < 0.05 * a.shape[0] * a.shape[1]  # one car's worth of blue


def test_text_is_drawn_and_batched_states_are_refused():
    env = make_driving_env("merge")
    states, _ = jax.jit(env.reset_batch)(jax.random.split(jax.random.key(0), 3))
    one = take_env(states, 1)
    plain = np.asarray(render_frame(env, one))
    texted = np.asarray(render_frame(env, one, text="t=0.0 s  v=5.0 m/s\nreturn 0.0"))
    assert plain.shape == (480, 480, 3)
    assert (plain != texted).any(axis=-1)[:40, :160].sum() > 100  # top-left corner changed
    with pytest.raises(ScnError, match="take_env"):
        render_frame(env, states)


def test_gif_and_png_strip_are_written_and_readable(tmp_path):
    env = make_driving_env("left_turn")
    state, _ = jax.jit(env.reset)(jax.random.key(1))
    step = jax.jit(env.step)
    frames = []
    for t in range(9):
        frames.append(render_frame(env, state, size=(160, 120), text=f"t={t / 10:.1f}"))
        state, *_ = step(state, jnp.array([1.0]))
    gif = save_animation(frames, tmp_path / "episode.gif")
    with Image.open(gif) as im:
        assert im.n_frames == 9 and im.size == (160, 120)
        assert im.info["duration"] == 100  # 10 fps
    png = save_animation(frames, tmp_path / "strip.png")
    with Image.open(png) as im:
        assert im.size == (6 * 160, 120)  # up to six evenly spaced frames
    assert Image.open(save_animation(frames[:2], tmp_path / "two.png")).size == (320, 120)
    with pytest.raises(ScnError, match=r"\.gif or \.png"):
        save_animation(frames, tmp_path / "episode.mp4")
    with pytest.raises(ScnError):
        save_animation([], tmp_path / "none.gif")
