"""Writing rendered frames: an animated GIF, an MP4 video or a PNG strip, all or nothing.

A file is written under a temporary name beside its target and renamed over it once complete,
so a failed or killed render leaves no partial file (and an earlier file of the name stays as it
was). MP4 goes through imageio's ffmpeg plugin, whose ``imageio-ffmpeg`` package ships the
ffmpeg binary (``pip install 'scn[video]'``); GIF and PNG need Pillow alone.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from scn.errors import ScnError, require

FORMATS = (".gif", ".mp4", ".png")
HOLD_S = 1.0
"""How long the last frame (the outcome and the final return) stays on screen."""
STRIP_FRAMES = 6


def check_output(out: str | os.PathLike) -> Path:
    """``out`` as a Path, refused unless it names a format we write (and, for .mp4, imageio's
    ffmpeg plugin is installed); before anything is played or written."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise ScnError(f"the output file must end in .gif, .mp4 or .png, got {out.name!r}")
    if suffix == ".mp4":
        require("imageio_ffmpeg", "video", "an .mp4 video")
    return out


def write_frames(frames: Sequence[Image.Image], out: str | os.PathLike, fps: float) -> Path:
    """Write ``frames`` (shown at ``fps``, the last one held ``HOLD_S``) to ``out``: .gif, .mp4,
    or .png (a strip of up to ``STRIP_FRAMES`` evenly spaced frames)."""
    out = check_output(out)
    if not frames:
        raise ScnError("no frames to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp-{os.getpid()}{out.suffix}")
    try:
        _WRITERS[out.suffix.lower()](list(frames), tmp, fps)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def _hold(fps: float) -> int:
    return max(1, round(HOLD_S * fps))


GIF_COLOURS = 64


def _palette(frames: list[Image.Image]) -> Image.Image:
    """One palette of ``GIF_COLOURS`` for the whole film, from four frames spread over it."""
    picks = [frames[int(i)] for i in np.unique(np.linspace(0, len(frames) - 1, 4).round())]
    w, h = picks[0].size
    mosaic = Image.new("RGB", (w * len(picks), h))
    for k, f in enumerate(picks):
        mosaic.paste(f.convert("RGB"), (k * w, 0))
    return mosaic.quantize(colors=GIF_COLOURS, method=Image.Quantize.MEDIANCUT)


def _gif(frames: list[Image.Image], path: Path, fps: float) -> None:
    """One shared palette and no dithering: a pixel that does not change keeps its index, so
    the frames compress far better than with Pillow's per-frame palettes and dithering
    (docs/results/gallery.md has the sizes). For quality, write an .mp4."""
    palette = _palette(frames)
    frames = [f.convert("RGB").quantize(palette=palette, dither=Image.Dither.NONE)
              for f in frames]
    ms = round(1000 / fps)
    frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:], loop=0,
                   duration=[ms] * (len(frames) - 1) + [ms * _hold(fps)], optimize=True)


def _mp4(frames: list[Image.Image], path: Path, fps: float) -> None:
    """H.264 in yuv420p (what browsers and players read), which needs even sizes: an odd width
    or height is padded by one pixel, never scaled."""
    import imageio.v2 as imageio

    w, h = frames[0].size
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    frames = [*frames, *[frames[-1]] * (_hold(fps) - 1)]
    with warnings.catch_warnings():  # JAX warns of any fork; this one execs ffmpeg at once
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        with imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264",
                                pixelformat="yuv420p", macro_block_size=1,
                                ffmpeg_log_level="error") as writer:
            for frame in frames:
                writer.append_data(np.pad(np.asarray(frame.convert("RGB")), pad, mode="edge"))


def _strip(frames: list[Image.Image], path: Path, fps: float) -> None:
    idx = np.unique(np.linspace(0, len(frames) - 1, min(STRIP_FRAMES, len(frames))).round())
    chosen = [frames[int(i)] for i in idx]
    w, h = chosen[0].size
    strip = Image.new("RGB", (w * len(chosen), h), (255, 255, 255))
    for k, f in enumerate(chosen):
        strip.paste(f.convert("RGB"), (k * w, 0))
    strip.save(path, format="PNG")


_WRITERS = {".gif": _gif, ".mp4": _mp4, ".png": _strip}
