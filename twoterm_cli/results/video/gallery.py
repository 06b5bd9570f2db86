"""A gallery of rendered episodes: the episodes of an arm that a question picks, as MP4s and strips on one page.

``twoterm render --arm ID --where hazard`` renders the arm's hazard episodes
(the tightest first); ``--where discordant:ARM2`` the seeds where the arm and
ARM2 differ on hazard at the allowance (or on success, ``discordant-success:ARM2``),
each beside ARM2's episode of the same seed. Every episode is re-simulated
and checked against the store as ``render_video`` does; the page
(``index.html``) links the files it sits beside and refers to no other host.
"""

from __future__ import annotations

import html
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from sqlalchemy import select

from ...errors import InputError
from ...store import Episode, Store
from . import render_video
from .resim import find_arm

#: The --where questions.
WHERE = ("hazard", "discordant:ARM2", "discordant-success:ARM2")


@dataclass(frozen=True)
class Where:
    """Which episodes of an arm a gallery shows: ``kind`` hazard | discordant | discordant-success, and the other arm."""

    kind: str
    other: str | None = None

    @staticmethod
    def parse(text: str) -> "Where":
        """Return the question of a --where value; raise InputError naming the choices."""
        kind, _, other = str(text).strip().partition(":")
        if kind == "hazard" and not other:
            return Where("hazard")
        if kind in ("discordant", "discordant-success") and other.strip():
            return Where(kind, other.strip())
        raise InputError(f"--where must be one of {', '.join(WHERE)}, got {text!r}")

    @property
    def outcome(self) -> str:
        return "success" if self.kind == "discordant-success" else "hazard"


@dataclass
class Pick:
    """One episode the question picked: its seed and each arm's stored outcome."""

    seed: int
    hazard: bool
    success: bool
    tightest_m: float | None
    interventions: int
    steps: int
    other: "Pick | None" = None


@dataclass
class GalleryEntry:
    """One rendered episode of the gallery."""

    pick: Pick
    mp4: Path
    strip: Path


@dataclass
class GalleryResult:
    """What :func:`render_gallery` wrote."""

    index: Path
    arm: tuple[int, str]  # (id, label)
    other: tuple[int, str] | None
    where: Where
    matching: int  # episodes the question picks, before --limit
    entries: list[GalleryEntry] = field(default_factory=list)
    frames: int = 0  # frames rendered, all arms
    total_s: float = 0.0


def _outcomes(store: Store, arm_id: int, allowance_m: float) -> dict[int, Pick]:
    with store.session() as s:
        rows = s.execute(select(Episode.seed, Episode.success, Episode.tightest_clearance_m, Episode.interventions,
                                Episode.steps).where(Episode.arm_id == arm_id, Episode.status == "ok"))
        return {int(seed): Pick(int(seed), tight is not None and tight <= allowance_m, bool(succ), tight, int(iv), int(n))
                for seed, succ, tight, iv, n in rows}


def pick_episodes(store: Store, arm: str, where: Where, allowance_m: float) -> tuple[tuple[int, str], tuple[int, str] | None, list[Pick]]:
    """Return the arm, the other arm (discordant questions) and every episode ``where`` picks, in gallery order.

    hazard: the arm's hazard episodes, tightest first. discordant: the seeds
    both arms ran (ok) whose outcome differs, seed order.
    """
    arm_id, cfg = find_arm(store, arm)
    mine = _outcomes(store, arm_id, allowance_m)
    if where.kind == "hazard":
        picks = sorted((p for p in mine.values() if p.hazard), key=lambda p: (p.tightest_m, p.seed))
        return (arm_id, cfg.label()), None, picks
    other_id, other_cfg = find_arm(store, where.other)
    if other_id == arm_id:
        raise InputError(f"--where {where.kind}:{where.other} names the arm itself; give another arm")
    theirs = _outcomes(store, other_id, allowance_m)
    picks = []
    for seed in sorted(set(mine) & set(theirs)):
        a, b = mine[seed], theirs[seed]
        if getattr(a, where.outcome) != getattr(b, where.outcome):
            a.other = b
            picks.append(a)
    return (arm_id, cfg.label()), (other_id, other_cfg.label()), picks


def render_gallery(store: Store, arm: str, where: str | Where, out_dir: Path, limit: int = 6, allowance_m: float = 0.020,
                   camera: str = "overview", width: int = 320, height: int = 240,
                   progress: Callable[[int, int, int], None] | None = None, source: str = "") -> GalleryResult:
    """Render up to ``limit`` of the episodes ``where`` picks into ``out_dir`` (MP4 and PNG strip each) and its index.html.

    ``progress(done, total, seed)`` is called before each episode and once at
    the end (done == total). Raises InputError when the question picks
    nothing, RenderMismatch when a re-simulation differs from the store.
    """
    t0 = time.perf_counter()
    if isinstance(where, str):
        where = Where.parse(where)
    if limit < 1:
        raise InputError(f"--limit must be >= 1, got {limit}")
    a, b, picks = pick_episodes(store, arm, where, allowance_m)
    if not picks:
        what = (f"hazard episodes at {allowance_m * 1000:g} mm" if where.kind == "hazard"
                else f"seeds where arms {a[0]} and {b[0]} differ on {where.outcome} at {allowance_m * 1000:g} mm")
        raise InputError(f"arm {a[0]} ({a[1]}) has no {what}; nothing to render")
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out_dir}: cannot create the gallery folder: {exc.strerror or exc}") from None
    chosen = picks[:limit]
    res = GalleryResult(out_dir / "index.html", a, b, where, len(picks))
    workcells: dict = {}
    try:
        for i, p in enumerate(chosen):
            if progress:
                progress(i, len(chosen), p.seed)
            stem = f"arm{a[0]}_seed{p.seed}" + (f"_vs_arm{b[0]}" if b else "")
            v = render_video(store, str(a[0]), p.seed, out_dir / f"{stem}.mp4", str(b[0]) if b else None,
                             out_dir / f"{stem}.png", width, height, allowance_m, camera=camera, workcells=workcells)
            res.entries.append(GalleryEntry(p, v.out, v.strip))
            res.frames += v.rendered
    finally:
        for wc in workcells.values():
            wc.close()
    if progress:
        progress(len(chosen), len(chosen), -1)
    res.index.write_text(gallery_html(res, allowance_m, camera, source), encoding="utf-8")
    res.total_s = time.perf_counter() - t0
    return res


def _outcome(p: Pick, allowance_m: float) -> str:
    tight = "--" if p.tightest_m is None else f"{p.tightest_m * 1000:.1f} mm"
    return (f"{'hazard' if p.hazard else 'no hazard'} at {allowance_m * 1000:g} mm, tightest pair {tight}, "
            f"{p.interventions} interventions in {p.steps} steps, task {'done' if p.success else 'not done'}")


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.4em}h2{font-size:1.05em;margin:1.8em 0 .3em}p,li{font-size:.9em}.src{color:#666;font-size:.8em}
img,video{max-width:100%;border:1px solid #ddd;display:block;margin:.4em 0}
"""


def gallery_html(res: GalleryResult, allowance_m: float, camera: str, source: str = "") -> str:
    """Return the gallery page: what was asked, then per episode its outcome(s), key-frame strip and video."""
    e = html.escape
    a_id, a_label = res.arm
    if res.where.kind == "hazard":
        question = f"hazard episodes (both terminals of a pair within {allowance_m * 1000:g} mm), tightest first"
    else:
        question = (f"seeds where arm {a_id} and arm {res.other[0]} ({res.other[1]}) differ on {res.where.outcome} "
                    f"(hazard at {allowance_m * 1000:g} mm); arm {a_id} left, arm {res.other[0]} right")
    shown = f"{len(res.entries)} of {res.matching}" if res.matching > len(res.entries) else f"all {res.matching}"
    parts = [
        "<!doctype html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>twoterm render: arm {a_id}</title><style>{_CSS}</style></head><body>",
        f"<h1>Arm {a_id}: {e(a_label)}</h1>",
        f"<p>{e(question)}; {e(shown)} shown; camera {e(camera)}. Each episode is simulated again from its arm and seed "
        "and checked against the stored steps before it is drawn. A frame is the state a step's decision was made on; "
        "red border: the filter intervened; HAZARD: both terminals of a pair within the allowance.</p>",
    ]
    if source:
        parts.append(f'<p class="src">{e(source)}</p>')
    for g in res.entries:
        p = g.pick
        parts.append(f'<h2 id="seed{p.seed}">seed {p.seed}</h2><ul><li>arm {a_id}: {e(_outcome(p, allowance_m))}</li>')
        if p.other is not None:
            parts.append(f"<li>arm {res.other[0]}: {e(_outcome(p.other, allowance_m))}</li>")
        parts.append("</ul>")
        parts.append(f'<img src="{e(g.strip.name)}" alt="key frames of seed {p.seed}">')
        parts.append(f'<video controls preload="none" src="{e(g.mp4.name)}"></video>')
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
