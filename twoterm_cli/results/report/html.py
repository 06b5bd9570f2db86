"""The report as one self-contained HTML page: every table with its figures, each captioned with its context.

Figures are embedded as base64 PNG (data: URIs) and the style sheet is
inline, so the page opens from a mail attachment or a laptop with no
network; nothing on it refers to another host.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path

from .tables import TableData

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.15em;margin-top:2.2em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0}
th,td{border-bottom:1px solid #e3e3e3;padding:.25em .6em;text-align:right;white-space:nowrap}
th{background:#f5f5f5;border-bottom:2px solid #bbb}td:first-child,th:first-child{text-align:left}
caption{caption-side:top;text-align:left;font-weight:600;padding:.3em 0}
.notes{font-size:.8em;color:#444;margin:.2em 0 1em 1.2em}.notes li{margin:.1em 0}
.warn{color:#a0440a;font-weight:600}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.8em;color:#444;margin-top:.3em}
.files{font-size:.8em;color:#666}.toc{font-size:.9em}
.scroll{overflow-x:auto}
details{margin:.3em 0;font-size:.9em}summary{cursor:pointer}tr.hz td{background:#fdf0ef}
figure.trace{margin:.6em 0}figure.trace svg{max-width:100%;height:auto;border:1px solid #eee}
"""


@dataclass
class Figure:
    """A figure as the page shows it: its PNG file and caption."""

    png: Path
    caption: str


@dataclass
class Section:
    """One table and the figures that go with it."""

    table: TableData
    figures: list[Figure] = field(default_factory=list)
    files: list[str] = field(default_factory=list)  # the table's own md/csv/tex next to the page


def _data_uri(png: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(png.read_bytes()).decode("ascii")


def _table_html(t: TableData) -> str:
    e = html.escape
    head = "".join(f"<th>{e(c)}</th>" for c in t.columns)
    body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in t.rows)
    return (f'<div class="scroll"><table id="table-{e(t.key)}"><caption>{e(t.title)}</caption>'
            f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>")


def _notes_html(t: TableData) -> str:
    e = html.escape
    items = "".join(f'<li class="warn">{e(n)}</li>' if "too few" in n else f"<li>{e(n)}</li>" for n in t.notes)
    return f'<ul class="notes">{items}</ul>'


def render(sections: list[Section], title: str, source: str, provenance_html: str = "", episodes_html: str = "") -> str:
    """Return the page's HTML for ``sections`` (every figure read from its PNG and embedded), then ``episodes_html``
    (the per-arm episode tables, .drill), ``provenance_html`` last."""
    e = html.escape
    toc = "".join(f'<li><a href="#{e(s.table.key)}">{e(s.table.title)}</a></li>' for s in sections)
    if episodes_html:
        toc += '<li><a href="#episodes">Episodes behind the tables</a></li>'
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        f"<p>{e(source)}. Seeds are matched per comparison: a row's rates are on the seeds its arm shares with its "
        "reference (its n); p-values are McNemar's exact test on every seed the two arms share, with the discordant counts (b/c) and the minimum detectable "
        "difference (MDD) at 80% power, and the paired difference of the rates with its 95% interval (Newcombe's "
        "hybrid score interval for paired proportions). Error bars: 95% Wilson intervals.</p>",
        f'<ol class="toc">{toc}</ol>',
    ]
    for s in sections:
        t = s.table
        parts.append(f'<section id="{e(t.key)}"><h2>{e(t.title)}</h2>')
        parts.append(_table_html(t))
        parts.append(_notes_html(t))
        for f in s.figures:
            alt = f.caption.split(".")[0]
            parts.append(f'<figure><img alt="{e(alt)}" src="{_data_uri(f.png)}"><figcaption>{e(f.caption)}</figcaption></figure>')
        if s.files:
            parts.append('<p class="files">files: ' + ", ".join(e(x) for x in s.files) + "</p>")
        parts.append("</section>")
    if episodes_html:
        parts.append(episodes_html)
    if provenance_html:
        parts.append(provenance_html)
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
