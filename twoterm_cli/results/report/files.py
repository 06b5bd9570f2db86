"""Write a report to a folder: index.html, every table as Markdown, CSV and LaTeX, and the figures as PNG and PDF."""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from ...errors import InputError, TwotermError
from ...filter.registry import FALLBACKS, PREDICATES
from .data import ArmData
from .figure import (arms_dot_figure, clearance_figure, composite_sweep_figure, fallback_figure, figure_title,
                     frontier_arms, frontier_figure, noise_figure, occupancy_figure, off_frontier_arms, save,
                     write_frontier)
from .drill import EpisodeDrill
from .html import Figure, Section, render
from .provenance import ReportProvenance
from .render import to_csv, to_latex, to_markdown
from .tables import TableData, _condition, _group, _safe, one_reference


class ReportNotWritten(TwotermError):
    """The report files could not be written where --out points (a file, a read-only place, a full disk)."""


def prepare_dir(out_dir: Path) -> None:
    """Create ``out_dir`` (and its parents) or raise ReportNotWritten saying why it cannot be."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ReportNotWritten(f"--out {out_dir} is not a directory (it, or a folder above it, is a file)") from None
    except OSError as exc:
        raise ReportNotWritten(f"--out {out_dir}: cannot create it: {exc.strerror or exc}") from None


@dataclass(frozen=True)
class ArmSelection:
    """Which arms the figures show: tokens are arm ids or stored predicate/fallback names ('none': the unfiltered arm)."""

    arms: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()

    @staticmethod
    def parse(arms: str | None, exclude: str | None) -> "ArmSelection":
        """Return the selection of --arms / --exclude (comma lists); raise InputError on an unknown token."""
        def toks(text: str | None, option: str) -> tuple[str, ...]:
            out = tuple(t.strip() for t in (text or "").split(",") if t.strip())
            for t in out:
                if not (t.isdigit() or t == "none" or t.replace("-", "_") in PREDICATES or t.replace("-", "_") in FALLBACKS):
                    names = ", ".join(["none", *PREDICATES, *FALLBACKS])
                    raise InputError(f"{option} {t!r}: give arm ids (twoterm sql \"SELECT * FROM arm_summary\") "
                                     f"or names from {names}")
            return tuple(t.replace("-", "_") for t in out)

        return ArmSelection(toks(arms, "--arms"), toks(exclude, "--exclude"))

    @staticmethod
    def _hits(a: ArmData, tokens: tuple[str, ...]) -> bool:
        c = a.config
        return any(t == str(a.id) or t == c.predicate or (c.fallback is not None and t == c.fallback) for t in tokens)

    def apply(self, arms: list[ArmData]) -> list[ArmData]:
        """Return the arms the figures show (the unfiltered arms stay unless excluded: they are the reference)."""
        out = [a for a in arms if not self.arms or self._hits(a, self.arms) or not a.config.filtered]
        return [a for a in out if not self._hits(a, self.exclude)]


def frontier_panels(arms: list[ArmData]) -> dict[str, list[ArmData]]:
    """Return the arms grouped into figure panels, one per workcell and policy that has filtered exact-geometry arms."""
    groups: dict[str, list[ArmData]] = {}
    for (wc, pol), g in _group([a for a in arms if a.n]).items():
        if _condition(g[0].config) == "carried":
            continue
        groups[f"{wc} ({pol})"] = g
    return {k: v for k, v in groups.items() if any(x.config.filtered and x.config.noise_kind == "none" for x in v)}


def _context_caption(t: TableData) -> str:
    keep = ("workcell", "policy", "hazard allowance", "matched episodes", "episodes:", "workcells:")
    ctx = [n for n in t.notes if n.startswith(keep) or "dropped" in n or "left out" in n]
    return "; ".join(ctx)


def _figures_for(t: TableData, every: list[ArmData], arms: list[ArmData], allowance_m: float, out_dir: Path,
                 error_bars: bool, written: list[Path]) -> list[Figure]:
    """Draw the figures that go with table ``t``; return them (their PNG and PDF appended to ``written``).

    ``every`` is the arms shown; ``arms`` the same with one unfiltered arm per
    trunk (:func:`one_reference`), which every figure but occupancy's uses.
    """
    figs: list[Figure] = []
    ctx = _context_caption(t)

    def add(fig, stem: str, what: str) -> None:
        paths = save(fig, out_dir / stem)
        written.extend(paths)
        figs.append(Figure(paths[0], f"{what}. {ctx}" if ctx else what))

    groups = _group(arms)
    if t.key == "reach":
        base = [a for a in arms if not a.config.filtered and a.n]
        # One workcell's unfiltered row alone would only repeat the first row of its frontier clearance figure.
        repeats = len(base) == 1 and any(any(x is base[0] for x in g) and any(a.config.filtered for a in frontier_arms(g))
                                         for g in groups.values())
        if base and not repeats:
            add(clearance_figure("Tightest simultaneous clearance, unfiltered policy", base, allowance_m), "clearance_reach",
                "Tightest simultaneous clearance per episode of the unfiltered policy, one row per workcell")
    elif t.key == "occupancy":
        if any(a.activations for a in every):
            add(occupancy_figure(every), "occupancy_figure", "Activation of each predicate evaluated offline, per margin")
    else:
        for (wc, pol), g in groups.items():
            g = [a for a in g if a.n]
            suffix = f"{_safe(wc)}_{_safe(pol)}"
            if t.key == f"frontier_{suffix}":
                fa = frontier_arms(g)
                if any(a.config.filtered for a in fa):
                    add(frontier_figure({f"{wc} ({pol})": fa}, allowance_m, error_bars), f"frontier_figure_{suffix}",
                        "Safety-utility frontier: task success against residual hazard, 95% Wilson intervals on both axes; "
                        "points labelled margin (margin/floor for the composite)")
                    add(clearance_figure(figure_title("Tightest simultaneous clearance", fa, width=58), fa, allowance_m),
                        f"clearance_{suffix}", "Tightest simultaneous clearance per episode, one row per frontier arm")
                off = off_frontier_arms(g)
                if off:
                    add(arms_dot_figure("Arms off the frontier", [a for a in g if not a.config.filtered] + off,
                                        allowance_m), f"arms_figure_{suffix}",
                        "Success and hazard of the arms without a margin sweep (such as the contact monitor), "
                        "95% Wilson intervals, the unfiltered arm as the black star")
            elif t.key == f"fallback_{suffix}":
                add(fallback_figure("Fallback strategies", [a for a in g if a.config.noise_kind == "none"],
                                    allowance_m), f"fallback_figure_{suffix}",
                    "Success and hazard per fallback, grouped by predicate operating point, 95% Wilson intervals")
            elif t.key == f"composite_sweep_{suffix}":
                sweep = [a for a in g if a.config.noise_kind == "none" and
                         (not a.config.filtered or (a.config.predicate == "composite" and a.config.fallback == "retreat"))]
                seeds = set.intersection(*(set(a.episodes) for a in sweep)) if sweep else set()
                add(composite_sweep_figure("Composite sweep", [a.restrict(seeds) for a in sweep], allowance_m),
                    f"composite_sweep_figure_{suffix}",
                    "The composite family as curves, one per span margin, from no floor (the conjunctive endpoint, "
                    "its marker) to floor = margin (the two-site endpoint, its marker); points labelled by floor")
            elif t.key == f"noise_{suffix}":
                add(noise_figure("Sensing error", g, allowance_m), f"noise_figure_{suffix}",
                    "Hazard against the standing bias's sigma, exact geometry at 0, 95% Wilson intervals")
    return figs


#: The files a report writes: a folder holding only these, and the marker, may be replaced whole.
_REPORT_FILE = re.compile(r"[^.][^/]*\.(html|md|csv|tex|png|pdf|json)")
#: Written into every report folder that is replaced whole: a folder without it (docs/, a folder of the user's
#: Markdown files) is never replaced, only written into.
MARKER = ".twoterm-report"
_MARKER_TEXT = "A twoterm report: the next `twoterm report --out` here replaces this folder whole.\n"
_NEW = ".new-"


def _replaceable(out_dir: Path) -> bool:
    """Return whether ``out_dir`` is empty, or a previous report holding nothing but report files."""
    try:
        with os.scandir(out_dir) as it:
            entries = list(it)
    except OSError:
        return False
    if not entries:
        return True
    names = {e.name for e in entries}
    return MARKER in names and all(e.is_file(follow_symlinks=False) and (e.name == MARKER or _REPORT_FILE.fullmatch(e.name))
                                   for e in entries)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories in one step (Linux renameat2 RENAME_EXCHANGE); return False where that is not available."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: the file system or kernel cannot; rename twice instead
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(new: Path, out_dir: Path) -> None:
    """Put the folder ``new`` in ``out_dir``'s place; the previous contents end up in ``new`` (removed by the caller)."""
    if _exchange(new, out_dir):
        return
    # Two renames: a kill between them leaves the previous report whole under the hidden sibling ".NAME.old-PID".
    old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
    os.rename(out_dir, old)
    os.rename(new, out_dir)
    shutil.rmtree(old, ignore_errors=True)


def _remove_stale(out_dir: Path) -> None:
    """Remove the hidden siblings left by reports into ``out_dir`` that were killed (their process is gone)."""
    for p in out_dir.parent.glob(f".{out_dir.name}.*-*"):
        m = re.fullmatch(re.escape(f".{out_dir.name}.") + r"(?:new|old)-(\d+)(?:-.*)?", p.name)
        if not m:
            continue
        try:
            os.kill(int(m.group(1)), 0)
            continue  # that report is still writing
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except (PermissionError, OverflowError):
            continue


def write_report(out_dir: Path, tables: list[TableData], arms: list[ArmData], allowance_m: float,
                 error_bars: bool = True, selection: ArmSelection | None = None, source: str = "twoterm report",
                 claims: list[TableData] = (), provenance: ReportProvenance | None = None,
                 episodes: EpisodeDrill | None = None) -> list[Path]:
    """Write index.html, the tables and the figures into ``out_dir``; return the paths written.

    ``selection`` chooses the arms the figures show (the tables always show
    every arm); ``source`` says on the page where the numbers come from;
    ``claims`` (the claims tables, one per policy group) come first.
    ``provenance`` (what computed the episodes) goes into provenance.json
    and the page's last section; ``episodes`` (.drill.episode_drill: every
    arm's episode table with its traces) the section before it.

    The report is written into a hidden sibling folder and swapped in when
    whole, so ``out_dir`` is always either the previous report or the new
    one (a report killed part-way leaves the previous one as it was). Only an
    empty folder or a previous report (its ``.twoterm-report`` marker, and
    nothing but report files) is replaced; any other folder (``--out .``,
    a folder of the user's own Markdown) or a symbolic link is written into.
    """
    import tempfile

    prepare_dir(out_dir)
    out_dir = Path(out_dir)
    staged = None
    if not out_dir.is_symlink() and _replaceable(out_dir):
        _remove_stale(out_dir)
        try:
            staged = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}{_NEW}{os.getpid()}-", dir=out_dir.parent))
            os.chmod(staged, out_dir.stat().st_mode & 0o7777)
        except OSError:
            staged = None  # the folder above is not writable: write in place
    if staged is None:
        return _write_files(out_dir, out_dir, tables, arms, allowance_m, error_bars, selection, source, claims, provenance,
                            episodes)
    try:
        written = _write_files(staged, out_dir, tables, arms, allowance_m, error_bars, selection, source, claims, provenance,
                               episodes)
        try:
            (staged / MARKER).write_text(_MARKER_TEXT)
        except OSError as exc:
            raise ReportNotWritten(f"--out {out_dir}: cannot write {out_dir / MARKER}: {exc.strerror or exc}") from None
        try:
            _swap_in(staged, out_dir)
        except OSError as exc:
            raise ReportNotWritten(f"--out {out_dir}: cannot put the new report in place: {exc.strerror or exc}") from None
    finally:
        shutil.rmtree(staged, ignore_errors=True)
    return [out_dir / p.relative_to(staged) for p in written]


def _write_files(where: Path, out_dir: Path, tables: list[TableData], arms: list[ArmData], allowance_m: float,
                 error_bars: bool, selection: ArmSelection | None, source: str,
                 claims: list[TableData] = (), provenance: ReportProvenance | None = None,
                 episodes: EpisodeDrill | None = None) -> list[Path]:
    """Write the report's files into the folder ``where`` (``out_dir`` or its staged sibling)."""
    shown = (selection or ArmSelection()).apply(arms)
    reference = one_reference(shown)  # occupancy needs its own unfiltered arm; the rest show one
    written: list[Path] = []
    sections: list[Section] = []
    try:
        for t in [*claims, *tables]:
            files = []
            for suffix, render_fn in ((".md", to_markdown), (".csv", to_csv), (".tex", to_latex)):
                path = where / f"{t.key}{suffix}"
                path.write_text(render_fn(t))
                written.append(path)
                files.append(path.name)
            figs = _figures_for(t, shown, reference, allowance_m, where, error_bars, written)
            sections.append(Section(t, figs, files + [f.png.name for f in figs]))
        panels = frontier_panels(reference)
        if len(panels) > 1:  # one panel: frontier.png would be its frontier_figure_* again
            written += write_frontier({k: frontier_arms(v) for k, v in panels.items()}, allowance_m, where, error_bars)
        if provenance is not None:
            path = where / "provenance.json"
            path.write_text(provenance.to_json())
            written.append(path)
        index = where / "index.html"
        index.write_text(render(sections, "twoterm report", source, provenance.to_html() if provenance is not None else "",
                                episodes.to_html() if episodes is not None else ""))
        written.append(index)
    except OSError as exc:
        failed = out_dir / Path(exc.filename).name if exc.filename else out_dir  # the staged folder is not the user's
        raise ReportNotWritten(f"--out {out_dir}: cannot write {failed}: {exc.strerror or exc}") from None
    return written
