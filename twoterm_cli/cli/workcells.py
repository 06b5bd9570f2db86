"""twoterm workcells: list the built-in workcells, show one's resolved parameters."""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from ..workcells import spec as wspec
from .common import handles_errors, out, plain

app = typer.Typer(help="List the built-in workcells or show one's resolved parameters.", invoke_without_command=True)


@app.callback()
@handles_errors
def list_workcells(ctx: typer.Context) -> None:
    """List the built-in workcells with a one-line description each."""
    if ctx.invoked_subcommand is not None:
        return
    t = Table("name", "condition", "payload", "policy", "description")
    for name in wspec.builtin_names():
        s = wspec.load(name)
        label = f"{name} (default)" if name == wspec.DEFAULT_WORKCELL else name
        t.add_row(*(Text(str(v)) for v in (label, s.condition, s.payload, s.policy, s.description)))
    out.print(t)


@app.command()
@handles_errors
def show(
    name: Annotated[str, typer.Argument(help="A built-in workcell name or a path to a workcell TOML file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """Print a workcell's resolved parameters (millimetres, degrees), after validation."""
    s = wspec.load(name)
    d = s.describe()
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
