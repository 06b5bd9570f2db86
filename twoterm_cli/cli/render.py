"""twoterm render: a stored episode as a video (re-simulated, checked against the store) and a PNG strip; or a gallery."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from ..errors import InputError
from .common import DbOption, app_db, app_quiet, err, handles_errors, say

# The --camera names (twoterm_cli.workcells.camera.CAMERAS), repeated so that --help needs no import of the renderer.
_CAMERAS = "overview|top|close|agentview"


@handles_errors
def render(
    arm: Annotated[str, typer.Option("--arm", help="Arm id, or at least 6 characters of its config hash.")],
    out: Annotated[Path, typer.Option("--out", metavar="FILE|DIR", help="MP4 file to write; with --where, the gallery's folder (DIR/index.html).")],
    seed: Annotated[Optional[int], typer.Option("--seed", metavar="SEED", help="Episode seed (stored for the arm); not with --where.")] = None,
    db: DbOption = None,
    where: Annotated[Optional[str], typer.Option("--where", metavar="QUESTION", help="Render a gallery of the arm's episodes instead: 'hazard' (its hazard episodes, tightest first), 'discordant:ARM2' (seeds where it and ARM2 differ on hazard, side by side) or 'discordant-success:ARM2'.")] = None,
    limit: Annotated[int, typer.Option("--limit", metavar="N", help="With --where: render at most N episodes.")] = 6,
    camera: Annotated[str, typer.Option("--camera", metavar=_CAMERAS, help="overview: the scene around the modules; top: straight down; close: framed on the nearest module's busbars; agentview: robosuite's front camera.")] = "overview",
    side_by_side: Annotated[Optional[str], typer.Option("--side-by-side", metavar="ARM2", help="A second arm of the same seed, rendered to the right.")] = None,
    strip: Annotated[Optional[Path], typer.Option("--strip", metavar="PNG", help="Also write a strip of key frames (start, first intervention, tightest pair, end).")] = None,
    width: Annotated[int, typer.Option("--width", help="Frame width in pixels, per arm (even, 16..640).")] = 320,
    height: Annotated[int, typer.Option("--height", help="Frame height in pixels (even, 16..480).")] = 240,
    allowance: Annotated[float, typer.Option("--allowance", help="Hazard allowance in mm for the HAZARD tag (and --where).")] = 20.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", metavar="", help="No progress bar or summary on stderr.")] = False,
) -> None:
    """Re-simulate one stored episode with an offscreen camera and write an MP4 with the filter's decisions overlaid.

    The episode is simulated again from its arm's stored identity and seed and
    compared with the stored steps first; a mismatch is refused. With --where,
    a batch: the episodes the question picks (at most --limit), each as an MP4
    and a key-frame strip, on one page DIR/index.html. MuJoCo renders with
    MUJOCO_GL (egl unless set; osmesa for software rendering).
    """
    # Imported here, not at the top: the CLI imports this module for --help (docs/architecture.md).
    from ..store.engine import StoreError, database_url, sqlite_path

    db = app_db(db)
    if not math.isfinite(allowance) or allowance < 0:
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    if camera not in _CAMERAS.split("|"):
        raise InputError(f"--camera must be one of {', '.join(_CAMERAS.split('|'))}, got {camera!r}")
    if where is None and seed is None:
        raise InputError("give --seed SEED (one episode) or --where QUESTION (a gallery)")
    if where is not None and (seed is not None or side_by_side is not None or strip is not None):
        raise InputError("--where renders a gallery: it takes no --seed, --side-by-side or --strip "
                         "(discordant:ARM2 puts ARM2 beside; every episode gets its strip)")
    if seed is not None and seed < 0:
        raise InputError(f"--seed must be >= 0, got {seed}")
    if limit < 1:
        raise InputError(f"--limit must be >= 1, got {limit}")
    path = sqlite_path(database_url(db))
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}; run an experiment first (e.g. twoterm frontier)")
    from ..store import open_store

    store = open_store(db, readonly=True)
    if where is not None:
        _gallery(store, arm, where, out, limit, allowance, camera, width, height, app_quiet(quiet), db)
        return
    from ..results.video import render_video

    res = render_video(store, arm, seed, out, side_by_side, strip, width, height, allowance / 1000.0, camera=camera)
    say(f"wrote {res.out} ({res.frames} frames, {res.size[0]}x{res.size[1]})" + (f" and {res.strip}" if res.strip else ""))
    if not app_quiet(quiet):
        say(f"rendered {res.rendered} frames at {res.frames_per_s:.1f} frames/s (simulation and rendering); "
            f"{res.total_s:.1f} s in all", console=err)


def _gallery(store, arm, where, out, limit, allowance, camera, width, height, quiet, db) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ..results.video.gallery import Where, render_gallery

    question = Where.parse(where)  # before anything is rendered: a bad question is the user's to fix first
    bar = Progress(TextColumn("[bold]episodes"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   TextColumn("{task.fields[seed]}", markup=False), console=err, disable=quiet or not err.is_terminal)
    task = None

    def progress(done: int, total: int, seed: int) -> None:
        nonlocal task
        if task is None:
            task = bar.add_task("episodes", total=total, seed="")
        bar.update(task, completed=done, seed=f"seed {seed}" if seed >= 0 else "")

    source = f"twoterm render --db {db or 'twoterm.db'} --arm {arm} --where {where} --limit {limit} --camera {camera}"
    with bar:
        res = render_gallery(store, arm, question, out, limit, allowance / 1000.0, camera, width, height, progress, source)
    say(f"wrote {res.index} ({len(res.entries)} of {res.matching} episodes, {res.frames} frames)")
    if not quiet:
        say(f"rendered {res.frames} frames in {res.total_s:.1f} s (simulation, rendering and encoding)", console=err)
