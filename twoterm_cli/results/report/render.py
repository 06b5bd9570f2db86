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


def _cell(v) -> str:
    # Numbers as numbers (repr-exact floats), empty for missing; booleans as true/false.
    if v is None or (isinstance(v, float) and v != v):
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def csv_columns(t: TableData) -> list[str]:
    """Return the CSV header: every key of the table's records, in first-seen order."""
    cols: dict[str, None] = {}
    for r in t.records:
        cols.update(dict.fromkeys(r))
    return list(cols)


def to_csv(t: TableData) -> str:
    """Return the table's numbers as CSV: one row per table row, context and counts included (notes left out).

    Unlike the display formats, cells are plain numbers (rates as fractions,
    lengths in mm as the column names say, empty where a value does not
    apply), so the file loads straight into a data frame.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if not t.records:  # a table built without records: its display cells
        w.writerow(t.columns)
        w.writerows(t.rows)
        return buf.getvalue()
    cols = csv_columns(t)
    w.writerow(cols)
    for r in t.records:
        w.writerow([_cell(r.get(c)) for c in cols])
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
