"""Top-down frames of the driving scenarios, as in the paper's figure: numpy + Pillow only.

``render_frame(env, state)`` draws one env's state: grass, grey roads with their lane markings,
the ego's track (faint), the goal (green bar across the track), traffic as red and the ego as a
blue oriented rectangle, and optional text. ``save_animation(frames, path)`` writes an animated
GIF (10 fps, the simulator's rate) or a PNG strip of up to six evenly spaced frames.

Frames are drawn at twice the requested size and downsampled (cheap anti-aliasing).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from scn.envs.driving.sim import box_corners
from scn.errors import ScnError

GRASS = (112, 138, 96)
ROAD = (96, 96, 100)
TRACK = (150, 170, 210)
GOAL = (60, 200, 90)
EGO = (30, 90, 230)
EGO_EDGE = (10, 40, 130)
TRAFFIC = (215, 40, 40)
TRAFFIC_EDGE = (110, 15, 15)
TEXT_BG = (0, 0, 0, 150)
SUPERSAMPLE = 2
DASH = (3.0, 3.0)  # m painted, m gap


def _to_pixels(points, view: tuple[float, float, float], size: tuple[int, int]) -> np.ndarray:
    """World points ``[..., 2]`` (m, y up) to pixel coordinates ``[..., 2]`` (y down)."""
    cx, cy, half = view
    w, h = size
    p = np.asarray(points, np.float64)
    scale = min(w, h) / (2 * half)
    return np.stack([(p[..., 0] - cx) * scale + w / 2, (cy - p[..., 1]) * scale + h / 2], axis=-1)


def _dashes(points: np.ndarray, on: float, off: float) -> list[np.ndarray]:
    """Split a polyline into painted pieces of ``on`` m every ``on + off`` m."""
    seg = np.diff(points, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    s = np.concatenate([[0.0], np.cumsum(lengths)])
    pieces = []
    start = 0.0
    while start < s[-1]:
        end = min(start + on, s[-1])
        pieces.append(np.stack([np.array([np.interp(t, s, points[:, 0]),
                                          np.interp(t, s, points[:, 1])])
                                for t in (start, end)]))
        start += on + off
    return pieces


def _single(state):
    """The state as numpy arrays, checking it is one env's."""
    s = np.asarray(state.s)
    if s.ndim != 0:
        raise ScnError(f"render_frame draws one env; got a batch of shape {s.shape} (pick one "
                       f"with scn.envs.driving.take_env(state, i) for batch-last states)")
    return {k: np.asarray(v) for k, v in state._asdict().items()}


_BACKGROUNDS: dict = {}


def _background(env, size: tuple[int, int]) -> tuple[Image.Image, tuple[float, float, float]]:
    """The static scene (roads, markings, track, goal) over the camera's bounds, drawn once per
    env and frame size: ``(image, (x min, y max, pixels per metre))``."""
    key = (id(env), size)
    if key in _BACKGROUNDS and _BACKGROUNDS[key][0] is env:
        return _BACKGROUNDS[key][1:]
    cfg, lay = env.config, env.layout
    x0, x1, y0, y1 = lay.view_bounds
    metre = min(size) * SUPERSAMPLE / (2 * lay.view[2])  # pixels per metre
    canvas = (round((x1 - x0) * metre), round((y1 - y0) * metre))
    img = Image.new("RGB", canvas, GRASS)
    draw = ImageDraw.Draw(img)
    view = ((x0 + x1) / 2, (y0 + y1) / 2, min(x1 - x0, y1 - y0) / 2)  # the whole canvas
    for points, width in lay.roads:
        pix = [tuple(p) for p in _to_pixels(points, view, canvas)]
        draw.line(pix, fill=ROAD, width=max(1, round(width * metre)), joint="curve")
    for points, dashed, colour in lay.markings:
        pieces = _dashes(np.asarray(points, np.float64), *DASH) if dashed else [points]
        for piece in pieces:
            pix = [tuple(p) for p in _to_pixels(piece, view, canvas)]
            draw.line(pix, fill=tuple(colour), width=max(1, round(0.15 * metre)))
    track = [tuple(p) for p in _to_pixels(lay.track.points, view, canvas)]
    draw.line(track, fill=TRACK, width=max(1, round(0.12 * metre)), joint="curve")
    # goal: a bar across the track at the goal arc length
    gx, gy, gh = (float(a) for a in lay.track.point_at(np.float32(lay.goal_s)))
    nx, ny = -np.sin(gh), np.cos(gh)
    half_lane = 0.5 * cfg.lane_width
    bar = _to_pixels([[gx - nx * half_lane, gy - ny * half_lane],
                      [gx + nx * half_lane, gy + ny * half_lane]], view, canvas)
    draw.line([tuple(p) for p in bar], fill=GOAL, width=max(2, round(0.6 * metre)))
    _BACKGROUNDS[key] = (env, img, (x0, y1, metre))
    return img, (x0, y1, metre)


def _camera(lay, ego_xy) -> tuple[float, float]:
    """Camera centre: the layout's, moved to keep the ego in the middle 60% of the frame and the
    frame inside the layout's bounds."""
    cx, cy, half = lay.view
    x0, x1, y0, y1 = lay.view_bounds
    ex, ey = ego_xy
    cx = float(np.clip(cx, ex - 0.6 * half, ex + 0.6 * half))
    cy = float(np.clip(cy, ey - 0.6 * half, ey + 0.6 * half))
    cx = float(np.clip(cx, x0 + half, x1 - half)) if x1 - x0 > 2 * half else (x0 + x1) / 2
    cy = float(np.clip(cy, y0 + half, y1 - half)) if y1 - y0 > 2 * half else (y0 + y1) / 2
    return cx, cy


def _frame_view(env, st, size: tuple[int, int]) -> tuple[float, float, float]:
    """``(camera x, camera y, half extent)`` of a frame of ``size`` for numpy state ``st``."""
    lay, half_wb = env.layout, 0.5 * env.config.wheelbase
    eh = float(st["ego_heading"])
    ecx, ecy = st["ego_x"] + half_wb * np.cos(eh), st["ego_y"] + half_wb * np.sin(eh)
    cx, cy = _camera(lay, (float(ecx), float(ecy)))
    metre = min(size) / (2 * lay.view[2])
    return cx, cy, min(size) / (2 * metre)


def world_to_pixel(env, state, points, size: tuple[int, int] = (480, 480)) -> np.ndarray:
    """Pixel coordinates ``[..., 2]`` (x right, y down) of world points ``[..., 2]`` (m) in the
    frame ``render_frame(env, state, size)`` draws (for overlays and tests)."""
    return _to_pixels(points, _frame_view(env, _single(state), size), size)


def render_frame(env, state, size: tuple[int, int] = (480, 480),
                 text: str | None = None) -> Image.Image:
    """One top-down RGB frame of a single env's ``state`` (see the module docstring)."""
    st = _single(state)
    cfg = env.config
    background, (bx0, by1, metre) = _background(env, size)
    big = (size[0] * SUPERSAMPLE, size[1] * SUPERSAMPLE)
    half_wb = 0.5 * cfg.wheelbase
    eh = float(st["ego_heading"])
    ecx, ecy = st["ego_x"] + half_wb * np.cos(eh), st["ego_y"] + half_wb * np.sin(eh)
    cx, cy, _ = _frame_view(env, st, size)
    left = round((cx - bx0) * metre - big[0] / 2)
    top = round((by1 - cy) * metre - big[1] / 2)
    img = Image.new("RGB", big, GRASS)  # grass wherever the frame leaves the background
    box = (max(left, 0), max(top, 0), min(left + big[0], background.width),
           min(top + big[1], background.height))
    if box[0] < box[2] and box[1] < box[3]:
        img.paste(background.crop(box), (box[0] - left, box[1] - top))
    draw = ImageDraw.Draw(img)
    view = (cx, cy, min(big) / (2 * metre))

    # vehicles: boxes centred half a wheelbase ahead of the rear axle
    hl, hw = 0.5 * cfg.car_length, 0.5 * cfg.car_width
    edge = max(1, round(0.12 * metre))
    for x, y, h in zip(st["x"], st["y"], st["heading"], strict=True):
        corners = box_corners(x + half_wb * np.cos(h), y + half_wb * np.sin(h), h, hl, hw)
        draw.polygon([tuple(p) for p in _to_pixels(corners, view, big)], fill=TRAFFIC,
                     outline=TRAFFIC_EDGE, width=edge)
    corners = box_corners(ecx, ecy, eh, hl, hw)
    draw.polygon([tuple(p) for p in _to_pixels(corners, view, big)], fill=EGO, outline=EGO_EDGE,
                 width=edge)

    frame = img.resize(size, Image.Resampling.LANCZOS)
    return caption(frame, text) if text else frame


def caption(frame: Image.Image, text: str) -> Image.Image:
    """``frame`` with ``text`` in white on a translucent box in its top-left corner (every
    ``scn render`` frame's time and return)."""
    size = frame.size
    overlay = Image.new("RGBA", size, (0, 0, 0, 0))
    odraw = ImageDraw.Draw(overlay)
    font = ImageFont.load_default(size=max(10, size[1] // 32))
    box = odraw.multiline_textbbox((6, 6), text, font=font)
    odraw.rectangle((box[0] - 4, box[1] - 4, box[2] + 4, box[3] + 4), fill=TEXT_BG)
    odraw.multiline_text((6, 6), text, fill=(255, 255, 255, 255), font=font)
    return Image.alpha_composite(frame.convert("RGBA"), overlay).convert("RGB")


def save_animation(frames: Sequence[Image.Image], path: str | Path, fps: float = 10.0,
                   strip_frames: int = 6) -> Path:
    """Write ``frames``: ``.gif`` -> animated GIF at ``fps`` (default 10, the simulator's rate);
    ``.png`` -> one horizontal strip of up to ``strip_frames`` evenly spaced frames."""
    path = Path(path)
    frames = list(frames)
    if not frames:
        raise ScnError("save_animation needs at least one frame")
    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        frames[0].save(path, save_all=True, append_images=frames[1:],
                       duration=round(1000 / fps), loop=0)
    elif suffix == ".png":
        idx = np.unique(np.linspace(0, len(frames) - 1, min(strip_frames, len(frames))).round())
        chosen = [frames[int(i)] for i in idx]
        w, h = chosen[0].size
        strip = Image.new("RGB", (w * len(chosen), h), (255, 255, 255))
        for k, f in enumerate(chosen):
            strip.paste(f.convert("RGB"), (k * w, 0))
        strip.save(path)
    else:
        raise ScnError(f"save_animation writes .gif or .png, got {path.name!r}")
    return path
