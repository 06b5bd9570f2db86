"""Commands loaded when they run: the root knows each command's name and one line, not its module.

Importing every command module to build the root command cost most of a
light command's time (the experiment commands import the filter core and
numpy, to generate options from the fallbacks' declarations). The root keeps
a table instead: name, ``module:attribute`` (a command function or a Typer
sub-app) and the line ``twoterm --help`` lists. ``twoterm CMD ...`` imports
CMD's module alone; ``twoterm --help`` imports none of them.

The listed line is a copy of the first paragraph of the command's own help
(its docstring, or the sub-app's ``help=``); tests/test_light_commands.py
checks every copy against the loaded command, and that ``twoterm --help``
prints the same with the commands loaded as without.

:class:`LazyCommands` is the group's ``commands`` mapping: its keys are the
table's names, in order, and looking one up loads it (so code that walks
``group.commands`` sees the real commands, built as Typer builds them).
While the group prints its own help it lists stand-ins (:class:`Listed`)
for the commands not yet loaded.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Callable, Iterator

from typer.core import TyperCommand, TyperGroup


@dataclass(frozen=True)
class Entry:
    """One command of a lazy group: its name, where it is defined, and its line in the group's help."""

    name: str
    target: str  # "module:attribute", the module relative to twoterm_cli.cli
    help: str  # the first paragraph of the command's help, as the group's --help lists it

    def resolve(self):
        """Import the module and return the command function or Typer app."""
        module, _, attr = self.target.partition(":")
        return getattr(importlib.import_module(f"{__package__}.{module}"), attr)


class Listed(TyperCommand):
    """The stand-in of a command not loaded yet: its name and help line, for the group's --help only."""


class LazyCommands(Mapping):
    """A group's commands: the table's names in order; a command is built the first time it is looked up."""

    def __init__(self, entries: tuple[Entry, ...], build: Callable[[Entry], object]):
        self._entries = {e.name: e for e in entries}
        self._build = build
        self._loaded: dict[str, object] = {}

    def __getitem__(self, name: str):
        if name not in self._loaded:
            self._loaded[name] = self._build(self._entries[name])  # KeyError for a name not in the table
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def loaded(self) -> list:
        """Return the commands built so far."""
        return list(self._loaded.values())

    def listed(self, name: str):
        """Return the command if built, else its stand-in (name and help line): what the group's help shows."""
        if name in self._loaded:
            return self._loaded[name]
        return Listed(name=name, help=self._entries[name].help)


def build(entry: Entry, *, rich_markup_mode, pretty_exceptions_short: bool, suggest_commands: bool):
    """Return the click command of ``entry`` exactly as Typer builds a registered command or sub-app."""
    import typer
    import typer.main

    target = entry.resolve()
    scratch = typer.Typer()
    if isinstance(target, typer.Typer):
        scratch.add_typer(target, name=entry.name)  # as app.add_typer(sub, name=...) records it
        return typer.main.get_group_from_info(scratch.registered_groups[0], pretty_exceptions_short=pretty_exceptions_short,
                                              rich_markup_mode=rich_markup_mode, suggest_commands=suggest_commands)
    scratch.command(entry.name)(target)  # as app.command(name)(fn) records it
    return typer.main.get_command_from_info(scratch.registered_commands[0], pretty_exceptions_short=pretty_exceptions_short,
                                            rich_markup_mode=rich_markup_mode)


class LazyGroup(TyperGroup):
    """A Typer group whose commands come from :attr:`entries`, each imported when it is first looked up.

    A subclass sets ``entries`` (in --help order) and ``pretty_exceptions_short``
    (its Typer app's); :meth:`finish` is applied to each command once built,
    and to each stand-in its help lists.
    """

    entries: tuple[Entry, ...] = ()
    pretty_exceptions_short: bool = True
    _listing = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.commands:  # app.command(...) or app.add_typer(...) on a lazy group's app would load at start-up
            raise TypeError(f"commands {', '.join(self.commands)} are registered on the Typer app: give each an Entry in "
                            f"{type(self).__name__}.entries instead (COMMANDS in twoterm_cli/cli/__init__.py)")
        self.commands = LazyCommands(tuple(self.entries), self._load)

    def _load(self, entry: Entry):
        cmd = build(entry, rich_markup_mode=self.rich_markup_mode, pretty_exceptions_short=self.pretty_exceptions_short,
                    suggest_commands=self.suggest_commands)
        self.finish(cmd)
        return cmd

    def finish(self, cmd) -> None:
        """Finish a command once it is built, or a stand-in before it is listed (nothing by default)."""

    def list_commands(self, ctx) -> list[str]:
        return list(self.commands)  # the names alone: TyperGroup's would look each one up (and so load it)

    def get_command(self, ctx, cmd_name: str):
        if cmd_name not in self.commands:
            return None
        if not self._listing:
            return self.commands[cmd_name]
        cmd = self.commands.listed(cmd_name)
        if isinstance(cmd, Listed):
            self.finish(cmd)
        return cmd

    def format_help(self, ctx, formatter) -> None:
        # The command list needs each command's line, not the command: stand-ins for those not loaded.
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False
