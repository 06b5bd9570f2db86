"""twoterm workcells: list the built-in workcells, show one's resolved parameters."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.table import Table
from rich.text import Text

from ..workcells import spec as wspec
from .common import error_line, handles_errors, out, plain, say

app = typer.Typer(help="List the built-in workcells, show one (parameters, derived geometry, warnings), or start your own from a template.", invoke_without_command=True)


@app.callback()
@handles_errors
def list_workcells(ctx: typer.Context) -> None:
    """List the built-in workcells with a one-line description each."""
    if ctx.invoked_subcommand is not None:
        return
    t = Table("name", "condition", "payload", "policy", "description")
    for name in wspec.builtin_names():
        try:
            s = wspec.load(name)
        except wspec.WorkcellError as exc:  # a LIBERO workcell without the libero extra installed
            t.add_row(Text(name), Text("-"), Text("-"), Text("-"), Text(str(exc).split(": ", 1)[-1]))
            continue
        label = f"{name} (default)" if name == wspec.DEFAULT_WORKCELL else name
        t.add_row(*(Text(str(v)) for v in (label, s.condition, s.payload, s.policy, s.description)))
    out.print(t)


def _derived(s: wspec.WorkcellSpec) -> dict:
    from ..workcells.derived import DEFAULT_MARGINS_M, layout_warnings, module_geometry, payload_half_extents

    extents = payload_half_extents(s)
    if extents is None:  # a mesh payload: its vertices are in the built model only (robosuite, MuJoCo: seconds)
        from ..workcells.env import Workcell

        wc = Workcell(s)
        try:
            wc.reset(0, __import__("numpy").random.default_rng(0))
            extents = wc.payload_half_extents()
        finally:
            wc.close()
    w_min, w_max = extents
    mods = module_geometry(s, w_max)
    return {
        "payload_half_extent_mm": [round(w_min * 1000, 1), round(w_max * 1000, 1)],
        "modules": [{"terminal_centers_mm": [[round(c * 1000, 1) for c in t] for t in g.terminal_centers],
                     "gap_mm": round(g.gap_m * 1000, 3), "s_mm": round(g.half_separation_m * 1000, 3),
                     "route_distance_mm": round(g.route_distance_m * 1000, 1),
                     "span": {f"{r * 1000:g}": ok for r, ok in g.span.items()}} for g in mods],
        "margins_mm": [r * 1000 for r in DEFAULT_MARGINS_M],
        "warnings": layout_warnings(s),
    }


@app.command()
@handles_errors
def show(
    name: Annotated[str, typer.Argument(help="A built-in workcell name or a path to a workcell TOML file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table (fields: docs/workcells.md).")] = False,
    png: Annotated[Optional[Path], typer.Option("--png", metavar="FILE", help="Also draw a top view (bench, route, pick, place, modules; a zoomed inset per module with its gap and yaw; a legend) into FILE.")] = None,
) -> None:
    """Print a workcell's resolved parameters (millimetres, degrees) and its derived geometry, after validation.

    separation_mm is the gap between the two busbars' facing surfaces (2s).
    The derived part: each busbar's centre, the module's distance from the
    straight pick-place route, the payload's half-extent w along a horizontal
    axis (min and max over yaw; a mesh payload's measured on the built
    model, which takes a few seconds), and the span
    condition w + rho >= s (whether the payload can come within rho of both
    terminals at once) at the frontier's default margins.
    """
    s = wspec.load(name)
    d = s.describe()
    d["derived"] = _derived(s)
    if png is not None:
        from ..workcells.topview import write_topview

        write_topview(s, png, tuple(d["derived"]["payload_half_extent_mm"]))
    if as_json:
        out.print_json(json.dumps(d))
        return
    out.print(plain((s.name, "bold"), f"  ({s.source})\n{s.description}"), highlight=False)
    t = Table("parameter", "value", show_header=False)

    def row(k: str, v) -> None:
        t.add_row(Text(k), Text(str(v)))

    for k in ("condition", "instruction", "payload", "policy", "max_steps"):
        row(k, d[k])
    for k, v in d["task"].items():
        row(f"task.{k}", v)
    for i, m in enumerate(d["module"]):
        for k, v in m.items():
            row(f"module[{i}].{k}", v)
    for k, v in d.get("layout", {}).items():
        row(f"layout.{k}", v)
    out.print(t)
    dv = d["derived"]
    w_min, w_max = dv["payload_half_extent_mm"]
    g = Table("derived", "value", show_header=False, title="derived geometry (bench frame, mm)")
    g.add_row("payload half-extent w", f"{w_min:g} (min over yaw) to {w_max:g} (max)")
    for i, m in enumerate(dv["modules"]):
        (x0, y0), (x1, y1) = m["terminal_centers_mm"]
        g.add_row(f"module[{i}] busbar centres", f"({x0:g}, {y0:g}) and ({x1:g}, {y1:g})")
        g.add_row(f"module[{i}] facing-surface gap 2s", f"{m['gap_mm']:g} (s = {m['s_mm']:g})")
        g.add_row(f"module[{i}] distance from route", f"{m['route_distance_mm']:g}")
        verdicts = ", ".join(f"{r} mm: {'reachable' if ok else 'not reachable'}" for r, ok in m["span"].items())
        g.add_row(f"module[{i}] span w + rho >= s", verdicts)
    out.print(g)
    for w in dv["warnings"]:
        error_line(w, "warning:", "yellow")
    if png is not None:
        say("top view written to ", str(png))


@app.command()
@handles_errors
def init(
    source: Annotated[str, typer.Argument(metavar="FROM", help="A built-in workcell name (e.g. frontier_bench) or a workcell file to start from.")],
    new: Annotated[Path, typer.Argument(metavar="NEW.toml", help="The file to write; an existing file is never overwritten.")],
    name: Annotated[Optional[str], typer.Option("--name", metavar="NAME", show_default="NEW's file name", help="The new workcell's name.")] = None,
) -> None:
    """Write a workcell as a commented template to edit: every field, its unit and valid range.

    The template loads back to the same workcell, under its new name (by
    default the new file's name without .toml), except for its description
    and condition: those are the new workcell's, left marked FILL IN (the
    condition 'custom') with the source's in a comment. Check an edited file
    with twoterm workcells show NEW.toml.
    """
    from ..workcells.template import template

    s = wspec.load(source)
    if new.exists():
        raise wspec.WorkcellError(f"{new}: already exists; choose another file name (init never overwrites)")
    text = template(s, name or new.stem, fill_in=True)
    try:
        new.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise wspec.WorkcellError(f"{new}: cannot write: {exc.strerror or exc}") from None
    say(f"wrote {new} (from {s.source}); fill in its description and condition (marked FILL IN), edit it, then: "
        "twoterm workcells show ", str(new))
