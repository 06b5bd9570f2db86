"""twoterm workcells: list the built-in workcells, show one's resolved parameters."""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.table import Table

from ..workcells import spec as wspec
from .common import handles_errors, out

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
        t.add_row(label, s.condition, s.payload, s.policy, s.description)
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
    out.print(f"[bold]{s.name}[/]  ({s.source})\n{s.description}", highlight=False)
    t = Table("parameter", "value", show_header=False)
    for k in ("condition", "instruction", "payload", "policy", "max_steps"):
        t.add_row(k, str(d[k]))
    for k, v in d["task"].items():
        t.add_row(f"task.{k}", str(v))
    for i, m in enumerate(d["module"]):
        for k, v in m.items():
            t.add_row(f"module[{i}].{k}", str(v))
    for k, v in d.get("layout", {}).items():
        t.add_row(f"layout.{k}", str(v))
    out.print(t)
