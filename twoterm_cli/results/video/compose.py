"""Overlay the per-step record on frames, join arms side by side, write the MP4 and the PNG strip (Pillow, imageio)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ...rollout.records import EpisodeRecord
from .resim import FPS, RenderDependencyMissing

INTERVENE_RGB = (230, 40, 40)
HAZARD_RGB = (255, 160, 0)
TEXT_RGB = (255, 255, 255)
BAND_RGB = (0, 0, 0)


def _pil():
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:
        raise RenderDependencyMissing("twoterm render needs the 'render' extra: pip install 'twoterm[render]'") from None
    return Image, ImageDraw, ImageFont


@functools.lru_cache(maxsize=16)
def _font(size: int):
    _, _, ImageFont = _pil()
    try:
        return ImageFont.load_default(size=size)  # Pillow >= 10.1 ships a scalable default font
    except TypeError:  # pragma: no cover - older Pillow
        return ImageFont.load_default()


def overlay_lines(rec: EpisodeRecord, t: int, allowance_m: float) -> tuple[list[str], bool, bool]:
    """Return (text lines, intervened, hazard) for frame ``t`` (step t; t == steps is the end state).

    The clearances shown are those of the module whose pair is nearest (the
    smaller of each pair's larger clearance): the two-terminal hazard measure.
    """
    n = rec.steps
    if t >= n:
        done = "task done" if rec.success else "not done"
        return [f"end  {n} steps  {done}", f"{rec.interventions} interventions"], False, False
    d = rec.true_clearance[t]  # (M, 2)
    m = int(np.argmin(d.max(axis=1)))
    c0, c1 = d[m] * 1000
    where = f"  module {m}" if d.shape[0] > 1 else ""
    # The terminals are named as the tables and the episode plot name them.
    lines = [f"step {t}{where}  terminals {c0:.1f} / {c1:.1f} mm"]
    slack = rec.slack[t]
    lines.append("slack -  (no filter)" if not np.isfinite(slack) else f"slack {slack * 1000:.1f} mm")
    rejected = bool(rec.rejected[t])
    if rejected:
        lines.append(f"INTERVENED: {rec.fallback[t]}")
    hazard = bool(d[m].max() <= allowance_m)
    return lines, rejected, hazard


#: Overlay text height in pixels: about a 20th of the frame, never under MIN_TEXT_PX where the frame's
#: width allows it (a strip or video is looked at at its own size, so the text must be legible there).
MIN_TEXT_PX, MAX_TEXT_PX = 11, 22
_PAD = 5  # pixels of band left and right of the text


def _measure():
    Image, ImageDraw, _ = _pil()
    return ImageDraw.Draw(Image.new("RGB", (1, 1)))


def text_size(w: int, h: int, texts: list[str]) -> int:
    """Return the overlay's font size (pixels) for a w x h frame: h/20 within [MIN_TEXT_PX, MAX_TEXT_PX], smaller
    only as far as needed for the longest word of ``texts`` to fit the width (never under 8); lines wrap at words."""
    size = min(MAX_TEXT_PX, max(MIN_TEXT_PX, h // 20))
    words = [x for t in texts for x in t.split()]
    probe = _measure()
    while size > 8 and max((probe.textlength(x, font=_font(size)) for x in words), default=0) > w - 2 * _PAD:
        size -= 1
    return size


def wrap(text: str, size: int, width: int) -> list[str]:
    """Return ``text`` broken at spaces into lines that fit ``width`` pixels at font ``size``."""
    probe, font = _measure(), _font(size)
    out: list[str] = []
    for word in text.split(" "):
        if out and probe.textlength(f"{out[-1]} {word}", font=font) <= width - 2 * _PAD:
            out[-1] = f"{out[-1]} {word}"
        else:
            out.append(word)
    return [line for line in out if line.strip()] or [""]


def annotate(frame: np.ndarray, title: str, lines: list[str], intervened: bool, hazard: bool,
             size: int | None = None) -> np.ndarray:
    """Return ``frame`` with a title, the text lines, and markers drawn on it (a red border on interventions).

    ``size`` is the font size in pixels (by default :func:`text_size` of these texts); a line too long for
    the frame wraps at spaces.
    """
    Image, ImageDraw, _ = _pil()
    h, w = frame.shape[:2]
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    if size is None:
        size = text_size(w, h, [title, *lines])
    font, step = _font(size), size + 3
    top = wrap(title, size, w)
    band = len(top) * step + 4
    draw.rectangle([0, 0, w, band], fill=BAND_RGB)
    for i, line in enumerate(top):
        draw.text((_PAD, 2 + i * step), line, fill=TEXT_RGB, font=font)
    bottom = [(piece, line.startswith("INTERVENED")) for line in lines for piece in wrap(line, size, w)]
    y0 = h - len(bottom) * step - 6
    draw.rectangle([0, y0, w, h], fill=BAND_RGB)
    for i, (line, red) in enumerate(bottom):
        draw.text((_PAD, y0 + 3 + i * step), line, fill=INTERVENE_RGB if red else TEXT_RGB, font=font)
    if hazard:
        label = "HAZARD"
        tw = draw.textlength(label, font=font)
        draw.rectangle([w - tw - 10, band + 2, w - 2, band + size + 8], fill=HAZARD_RGB)
        draw.text((w - tw - 6, band + 4), label, fill=BAND_RGB, font=font)
    if intervened:
        b = max(3, h // 60)
        for k in range(b):
            draw.rectangle([k, k, w - 1 - k, h - 1 - k], outline=INTERVENE_RGB)
    return np.asarray(img)


def annotated_frames(frames: list[np.ndarray], rec: EpisodeRecord, title: str, allowance_m: float) -> list[np.ndarray]:
    """Return every frame with its overlay, in one font size for the whole episode (the text does not jump)."""
    if not frames:
        return []
    h, w = frames[0].shape[:2]
    overlays = [overlay_lines(rec, t, allowance_m) for t in range(len(frames))]
    size = text_size(w, h, [title, "HAZARD", *{line for lines, _, _ in overlays for line in lines}])
    return [annotate(f, title, *ov, size=size) for f, ov in zip(frames, overlays)]


def side_by_side(columns: list[list[np.ndarray]]) -> list[np.ndarray]:
    """Return frames of the columns joined left to right; a shorter episode holds its last frame."""
    n = max(len(c) for c in columns)
    gap = np.full((columns[0][0].shape[0], 4, 3), 255, dtype=np.uint8)
    out = []
    for t in range(n):
        parts = []
        for i, c in enumerate(columns):
            if i:
                parts.append(gap)
            parts.append(c[min(t, len(c) - 1)])
        out.append(np.concatenate(parts, axis=1))
    return out


def write_mp4(frames: list[np.ndarray], path: Path, fps: int = FPS) -> None:
    """Write ``frames`` as an H.264 MP4 (yuv420p, so every player opens it) with imageio-ffmpeg's bundled ffmpeg."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary ships in its wheel)
    except ImportError:
        raise RenderDependencyMissing("twoterm render needs the 'render' extra: pip install 'twoterm[render]'") from None
    h, w = frames[0].shape[:2]
    if h % 2 or w % 2:
        raise ValueError(f"H.264 needs even frame sizes, got {w}x{h}")
    # macro_block_size=1: keep the exact size (imageio would otherwise resize to multiples of 16).
    with imageio.get_writer(str(path), fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=1,
                            ffmpeg_log_level="error", output_params=["-crf", "28", "-preset", "medium"]) as wr:
        for f in frames:
            wr.append_data(f)


def key_frames(records: list[EpisodeRecord], count: int = 5) -> list[int]:
    """Return up to ``count`` sorted frame indices that tell the episodes: start, each one's first intervention
    and tightest pair, the end, then evenly spaced ones."""
    n = max(r.steps for r in records)
    picks = [0, n]
    for r in records:
        if r.rejected.any():
            picks.append(int(np.argmax(r.rejected)))
    for r in records:
        if r.steps:
            picks.append(int(np.argmin(r.true_clearance.max(axis=2).min(axis=1))))
    picks += [int(round(x)) for x in np.linspace(0, n, count + 2)[1:-1]]
    chosen: list[int] = []
    for p in picks:
        if p not in chosen and len(chosen) < count:
            chosen.append(p)
    return sorted(chosen)


def write_strip(frames: list[np.ndarray], indices: list[int], path: Path, scale: float = 1.0, vertical: bool = False) -> None:
    """Write the frames at ``indices`` as one PNG, left to right (or top to bottom), optionally scaled."""
    Image, _, _ = _pil()
    tiles = [Image.fromarray(frames[min(i, len(frames) - 1)]) for i in indices]
    if scale != 1.0:
        tiles = [t.resize((max(1, int(t.width * scale)), max(1, int(t.height * scale))), Image.LANCZOS) for t in tiles]
    gap = 4 * (len(tiles) - 1)
    if vertical:
        size = (max(t.width for t in tiles), sum(t.height for t in tiles) + gap)
    else:
        size = (sum(t.width for t in tiles) + gap, max(t.height for t in tiles))
    strip = Image.new("RGB", size, (255, 255, 255))
    at = 0
    for t in tiles:
        strip.paste(t, (0, at) if vertical else (at, 0))
        at += (t.height if vertical else t.width) + 4
    strip.save(str(path), optimize=True)
