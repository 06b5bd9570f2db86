"""twoterm render: a stored episode as a video (re-simulated, checked against the store) and a PNG strip."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .common import DbOption, app_db, app_quiet, err, handles_errors, say


@handles_errors
def render(
    arm: Annotated[str, typer.Option("--arm", help="Arm id, or at least 6 characters of its config hash.")],
    seed: Annotated[int, typer.Option("--seed", help="Episode seed (stored for the arm).")],
    out: Annotated[Path, typer.Option("--out", help="MP4 file to write.")],
    db: DbOption = None,
    side_by_side: Annotated[Optional[str], typer.Option("--side-by-side", metavar="ARM2", help="A second arm of the same seed, rendered to the right.")] = None,
    strip: Annotated[Optional[Path], typer.Option("--strip", metavar="PNG", help="Also write a strip of key frames (start, first intervention, tightest pair, end).")] = None,
    width: Annotated[int, typer.Option("--width", help="Frame width in pixels, per arm (even, 16..640).")] = 320,
    height: Annotated[int, typer.Option("--height", help="Frame height in pixels (even, 16..480).")] = 240,
    allowance: Annotated[float, typer.Option("--allowance", help="Hazard allowance in mm for the HAZARD tag.")] = 20.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", metavar="", help="No summary on stderr.")] = False,
) -> None:
    """Re-simulate one stored episode with an offscreen camera and write an MP4 with the filter's decisions overlaid.

    The episode is simulated again from its arm's stored identity and seed and
    compared with the stored steps first; a mismatch is refused. MuJoCo renders
    with MUJOCO_GL (egl unless set; osmesa for software rendering).
    """
    # Imported here, not at the top: the CLI imports this module for --help (docs/architecture.md).
    from ..store.engine import StoreError, database_url, sqlite_path

    db = app_db(db)
    if not math.isfinite(allowance) or allowance < 0:
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    if seed < 0:
        raise InputError(f"--seed must be >= 0, got {seed}")
    path = sqlite_path(database_url(db))
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}; run an experiment first (e.g. twoterm frontier)")
    from ..store import open_store
    from ..video import render_video

    store = open_store(db, readonly=True)
    res = render_video(store, arm, seed, out, side_by_side, strip, width, height, allowance / 1000.0)
    say(f"wrote {res.out} ({res.frames} frames, {res.size[0]}x{res.size[1]})" + (f" and {res.strip}" if res.strip else ""))
    if not app_quiet(quiet):
        say(f"rendered {res.rendered} frames at {res.frames_per_s:.1f} frames/s (simulation and rendering); "
            f"{res.total_s:.1f} s in all", console=err)
