"""Every command has help text; the top-level help lists the paper's subcommands."""

import tomllib
from pathlib import Path

import typer
from typer.testing import CliRunner

from twoterm_cli.cli import app


def _commands(group, prefix=()):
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


def test_every_subpackage_is_shipped():
    # The wheel lists its packages explicitly (workcells/ and migrations/ are mapped
    # into it); a new subpackage missing from that list would vanish from an install.
    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "twoterm_cli").rglob("__init__.py")}
    assert found <= listed, f"not in pyproject.toml [tool.setuptools] packages: {sorted(found - listed)}"
