"""Render tables for the terminal (Rich) and for papers (Markdown, CSV, LaTeX booktabs)."""

from __future__ import annotations

import csv
import io

from rich.table import Table

from .tables import TableData


def to_rich(t: TableData) -> Table:
    """Return a Rich table with the notes as its caption."""
    rt = Table(*t.columns, title=t.title, caption="; ".join(t.notes), caption_justify="left")
    for r in t.rows:
        rt.add_row(*r)
    return rt


def to_markdown(t: TableData) -> str:
    """Return a GitHub-flavoured Markdown table with a title line and notes."""
    lines = [f"**{t.title}**", "", "| " + " | ".join(t.columns) + " |", "|" + "|".join("---" for _ in t.columns) + "|"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in t.rows]
    lines += ["", *(f"- {n}" for n in t.notes)]
    return "\n".join(lines) + "\n"


def to_csv(t: TableData) -> str:
    """Return the table as CSV (header row, then rows; notes are left out)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(t.columns)
    w.writerows(t.rows)
    return buf.getvalue()


def _tex(s: str) -> str:
    for a, b in (("\\", "\\textbackslash{}"), ("&", "\\&"), ("%", "\\%"), ("_", "\\_"), ("#", "\\#"), (">", "$>$"), ("<", "$<$")):
        s = s.replace(a, b)
    return s


def to_latex(t: TableData) -> str:
    """Return a booktabs table environment with the title as caption and notes as a footnote line."""
    spec = "@{}l" + "r" * (len(t.columns) - 1) + "@{}"
    lines = ["\\begin{table}[t]", f"\\caption{{{_tex(t.title)}}}", f"\\label{{tab:{_tex(t.key)}}}", "\\centering", "\\small",
             f"\\begin{{tabular}}{{{spec}}}", "\\toprule", " & ".join(_tex(c) for c in t.columns) + " \\\\", "\\midrule"]
    lines += [" & ".join(_tex(c) for c in r) + " \\\\" for r in t.rows]
    lines += ["\\bottomrule", "\\end{tabular}", f"\\par\\footnotesize {_tex('; '.join(t.notes))}", "\\end{table}"]
    return "\n".join(lines) + "\n"
