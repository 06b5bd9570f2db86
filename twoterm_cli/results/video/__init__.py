"""Episode videos: ``render_video`` re-simulates stored episodes (checked against the store) and writes MP4 + PNG strip."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import InputError
from ...store import Store
from ...workcells.camera import CAMERAS, camera_view
from ..report.tables import arm_label
from .compose import annotated_frames, key_frames, side_by_side, write_mp4, write_strip
from .resim import (FPS, RenderDependencyMissing, RenderMismatch, Rendered, StoredEpisode, check_match, find_arm,
                    load_episode, nearest_module, render_arm, simulate)


@dataclass
class VideoResult:
    """What :func:`render_video` wrote, and how fast."""

    out: Path
    strip: Path | None
    frames: int
    size: tuple[int, int]  # (width, height) of the video
    arms: list[tuple[int, str]]  # (arm id, label) left to right
    key_frames: list[int] = field(default_factory=list)
    rendered: int = 0  # frames rendered, all arms (a side-by-side frame holds one of each)
    render_s: float = 0.0  # re-simulation with rendering, all arms
    total_s: float = 0.0  # everything, overlay and encoding included

    @property
    def frames_per_s(self) -> float:
        """Return the frames simulated and rendered per second of re-simulation, over all arms."""
        return self.rendered / self.render_s if self.render_s else float("nan")


def render_video(store: Store, arm: str, seed: int, out: Path, side_by_side_arm: str | None = None,
                 strip: Path | None = None, width: int = 320, height: int = 240, allowance_m: float = 0.020,
                 strip_frames: int = 5, camera: str = "overview", workcells: dict | None = None) -> VideoResult:
    """Re-simulate arm ``arm`` (and ``side_by_side_arm``) at ``seed``, check each against the store, write the video.

    ``arm`` is an arm id or a config-hash prefix. Each frame shows step,
    the nearest module's two terminal clearances, the slack, and on
    intervention steps a red border and the fallback's name; a HAZARD tag
    marks states within ``allowance_m`` of both terminals. ``camera`` is one
    of :data:`~twoterm_cli.workcells.camera.CAMERAS` (``close`` frames the
    module whose pair came nearest in the first arm's episode).
    ``workcells`` caches built workcells across calls (the caller closes
    them); without it they are built and closed here. Raises
    RenderMismatch if a re-simulation differs from its stored steps.
    """

    t0 = time.perf_counter()
    out = Path(out)
    if out.suffix.lower() != ".mp4":
        raise InputError(f"--out must name an .mp4 file, got {str(out)!r}")
    if strip is not None and Path(strip).suffix.lower() != ".png":
        raise InputError(f"--strip must name a .png file, got {str(strip)!r}")
    if width % 2 or height % 2:
        raise InputError(f"--width and --height must be even (H.264), got {width}x{height}")
    refs = [arm] + ([side_by_side_arm] if side_by_side_arm is not None else [])
    # Every episode is found (and refused if absent) before the first one is simulated.
    stored = [load_episode(store, r, seed) for r in refs]
    view = camera_view(camera, nearest_module(stored[0].true_clearance))
    columns, records, arms, render_s = [], [], [], 0.0
    own = workcells is None
    workcells = {} if own else workcells
    try:
        for st in stored:
            rd = simulate(st.arm, seed, width, height, workcells, view)
            check_match(st, rd.record)
            render_s += rd.sim_s
            title = f"arm {st.arm_id}: {arm_label(st.arm)}  seed {seed}"
            columns.append(annotated_frames(rd.frames, rd.record, title, allowance_m))
            records.append(rd.record)
            arms.append((st.arm_id, arm_label(st.arm)))
    finally:
        if own:
            for wc in workcells.values():
                wc.close()
    frames = side_by_side(columns) if len(columns) > 1 else columns[0]
    out.parent.mkdir(parents=True, exist_ok=True)
    write_mp4(frames, out)
    picks = key_frames(records, strip_frames)
    if strip is not None:
        Path(strip).parent.mkdir(parents=True, exist_ok=True)
        # Side by side, the arms' frames stay in rows: one row per key frame, the arms compared across.
        # At full size: the overlay's text is sized to be legible at the frame's own size.
        write_strip(frames, picks, Path(strip), vertical=len(columns) > 1)
    h, w = frames[0].shape[:2]
    return VideoResult(out, Path(strip) if strip else None, len(frames), (w, h), arms, picks,
                       sum(len(c) for c in columns), render_s, time.perf_counter() - t0)


__all__ = ["FPS", "RenderDependencyMissing", "RenderMismatch", "Rendered", "StoredEpisode", "VideoResult", "check_match",
           "find_arm", "load_episode", "render_arm", "render_video", "simulate"]
