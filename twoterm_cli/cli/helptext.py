"""How every command's help and usage errors read: placeholders, flags, one-line errors.

Typer's defaults show ``<bool>`` beside every flag (``--help`` included),
``<str>``/``<float>`` beside options the code gave no placeholder, ``{name}``
for arguments, and usage errors in a framed panel unlike every other error
twoterm prints. :class:`TwotermGroup` (the root command's class) fixes all
commands at once, those added later included, so a new command needs nothing.
"""

from __future__ import annotations

import sys

from rich.markup import escape
from typer.core import TyperGroup

from .common import error_line

from typer import _click


def _placeholder(param) -> str:
    import enum
    from pathlib import Path

    ann = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    if isinstance(ann, type) and issubclass(ann, enum.Enum):
        return "|".join(str(m.value) for m in ann)
    if param.param_type_name == "argument":
        return (param.name or "VALUE").upper()
    if ann is int:
        return "N"
    if ann is float:
        return "NUMBER"
    if isinstance(ann, type) and issubclass(ann, Path):
        return "PATH"
    return "TEXT"


def tidy(cmd) -> None:
    """Give every parameter of ``cmd`` (and of its subcommands) a plain placeholder; flags none."""
    # Help is plain text: "[default: 20]" written in a help string must print, not vanish as Rich markup.
    if cmd.help and "[" in cmd.help:
        cmd.help = escape(cmd.help)
    for p in cmd.params:
        if getattr(p, "help", None) and "[" in p.help:
            p.help = escape(p.help)
        if getattr(p, "is_flag", False) or getattr(p, "count", False):
            if p.metavar is None:
                p.metavar = ""
        elif p.metavar is None:
            p.metavar = _placeholder(p)
        if p.param_type_name == "argument":
            # The name says what it is (NAME, STATEMENT); no "<str>" beside it, no "{NAME}" in the usage line.
            shown = p.metavar + ("..." if p.nargs != 1 else "")
            p.display_type_rich = lambda ctx: None
            p._usage_display_name = lambda shown=shown, required=p.required: shown if required else f"[{shown}]"
    if not getattr(cmd, "_twoterm_help_tidy", False):
        original = cmd.get_help_option

        def get_help_option(ctx, _original=original):
            opt = _original(ctx)
            if opt is not None:
                opt.metavar = ""
            return opt

        cmd.get_help_option = get_help_option
        cmd._twoterm_help_tidy = True
    for sub in getattr(cmd, "commands", {}).values():
        tidy(sub)


class TwotermGroup(TyperGroup):
    """The root command: tidy help for every command, and usage errors as one line (exit 2)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        tidy(self)

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _click.exceptions.ClickException as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # `twoterm` alone: the help is printed, as Typer does
                sys.exit(exc.exit_code)
            ctx = getattr(exc, "ctx", None)
            hint = f" (see: {ctx.command_path} --help)" if ctx is not None else ""
            error_line(f"{exc.format_message()}{hint}")
            sys.exit(2 if isinstance(exc, _click.exceptions.UsageError) else exc.exit_code)
        except _click.exceptions.Abort:
            error_line("aborted", "interrupted:", "yellow")
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)
