"""Every command has help text; the top-level help lists the paper's subcommands."""

import click
import typer
from typer.testing import CliRunner

from twoterm_cli.cli import app


def _commands(group: click.Group, prefix=()):
    for name, cmd in group.commands.items():
        yield (*prefix, name), cmd
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, (*prefix, name))


def test_every_command_has_help():
    root = typer.main.get_command(app)
    names = []
    for path, cmd in _commands(root):
        names.append(" ".join(path))
        assert (cmd.help or "").strip(), f"{' '.join(path)} has no help text"
        r = CliRunner().invoke(app, [*path, "--help"])
        assert r.exit_code == 0, r.output
        for p in cmd.params:
            if type(p).__name__.endswith("Option") and p.name != "help":
                assert (p.help or "").strip(), f"{' '.join(path)} {p.opts[0]} has no help text"
    for required in ("reach", "occupancy", "frontier", "fallback", "noise", "report", "sql", "db upgrade", "db info", "workcells", "workcells show"):
        assert required in names


def test_top_level_help():
    r = CliRunner().invoke(app, ["--help"])
    assert r.exit_code == 0
    for c in ("reach", "occupancy", "frontier", "fallback", "noise", "report"):
        assert c in r.output
