"""Write a report to a folder: every table as Markdown, CSV and LaTeX, and the frontier figures."""

from __future__ import annotations

from pathlib import Path

from ..errors import TwotermError
from .data import ArmData
from .figure import write_frontier
from .render import to_csv, to_latex, to_markdown
from .tables import TableData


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


def frontier_panels(arms: list[ArmData]) -> dict[str, list[ArmData]]:
    """Return the arms grouped into figure panels, one per workcell and policy that has filtered exact-geometry arms."""
    groups: dict[str, list[ArmData]] = {}
    for a in arms:
        if a.n:
            groups.setdefault(f"{a.config.workcell} ({a.config.policy})", []).append(a)
    return {k: v for k, v in groups.items() if any(x.config.filtered and x.config.noise_kind == "none" for x in v)}


def write_report(out_dir: Path, tables: list[TableData], arms: list[ArmData], allowance_m: float,
                 error_bars: bool = False) -> list[Path]:
    """Write the tables and figures into ``out_dir``; return the paths written."""
    prepare_dir(out_dir)
    written: list[Path] = []
    try:
        for t in tables:
            for suffix, render in ((".md", to_markdown), (".csv", to_csv), (".tex", to_latex)):
                path = out_dir / f"{t.key}{suffix}"
                path.write_text(render(t))
                written.append(path)
        panels = frontier_panels(arms)
        if panels:
            written += write_frontier(panels, allowance_m, out_dir, error_bars)
    except OSError as exc:
        where = exc.filename or out_dir
        raise ReportNotWritten(f"--out {out_dir}: cannot write {where}: {exc.strerror or exc}") from None
    return written
