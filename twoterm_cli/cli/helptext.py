"""How every command's help and errors read: placeholders, flags, one-line errors, quiet broken pipes.

Typer's defaults show ``<bool>`` beside every flag (``--help`` included),
``<str>``/``<float>`` beside options the code gave no placeholder, ``{name}``
for arguments, and usage errors in a framed panel unlike every other error
twoterm prints. :class:`TwotermGroup` (the root command's class) fixes all
commands at once, those added later included, so a new command needs nothing.

It also owns how a command ends when something other than the command's own
error handling stops it: a reader that went away (``| head``) ends quietly
with 141 (128 + SIGPIPE, what ``cat`` gives), Ctrl-C that no command caught
prints one line and exits 130, and :func:`run` (the console script's outermost
frame) turns any exception that is not twoterm's own into one line saying it
is a bug, with the traceback only under ``TWOTERM_DEBUG=1`` or ``--debug``.
"""

from __future__ import annotations

import errno
import os
import sys

import typer
from rich.markup import escape
from typer.core import TyperGroup

from ..errors import TwotermError
from .coercion import defer_pydantic
from .common import error_line


def _click_exceptions():
    """Return the module holding ClickException and UsageError for the installed typer.

    typer 0.29 bundles its own copy of click as ``typer._click`` (whose
    exceptions module has no ``Abort``: that is ``typer.Abort``); earlier
    typer used the click package, whose classes typer's parser raises there.
    """
    try:
        from typer._click import exceptions
    except ImportError:  # typer that runs on the click package
        from click import exceptions
    return exceptions


_X = _click_exceptions()
#: Abort as the installed typer raises it (typer.Abort is public in every version; click's, where click is the parser).
ABORTS = tuple({typer.Abort, *(a for a in (getattr(_X, "Abort", None),) if isinstance(a, type))})

#: Exit status of a command whose reader went away (128 + SIGPIPE, as a shell reports ``yes | head``).
BROKEN_PIPE_EXIT = 141
#: Set by the root callback's --debug: print the traceback of an unexpected error.
DEBUG = {"on": False}


class _CtrlC(Exception):
    """Ctrl-C that no command caught, carried past typer (which would turn it into a silent exit 130)."""


def _broken_pipe(exc: BaseException | None) -> bool:
    """Return whether ``exc`` is, or was raised while handling, a write to a closed pipe."""
    seen = 0
    while exc is not None and seen < 20:
        if isinstance(exc, OSError) and exc.errno == errno.EPIPE:
            return True
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return False


def _quiet_pipe() -> None:
    """Point stdout at /dev/null so nothing more (not even the exit's flush) fails on the closed pipe."""
    for stream in (sys.stdout, sys.__stdout__):
        try:
            fd = stream.fileno()
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, fd)
            os.close(devnull)
            return
        except (AttributeError, OSError, ValueError):  # no real file descriptor (a test runner's buffer)
            continue


def _say_interrupted() -> None:
    try:
        error_line("stopped by Ctrl-C", "interrupted:", "yellow")
    except BaseException:  # stderr itself may be gone; the exit status still says it
        pass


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
        defer_pydantic(p)  # cli/coercion.py: a light command imports no Pydantic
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
                defer_pydantic(opt)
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

    # typer turns KeyboardInterrupt into a silent exit 130; carry it past as _CtrlC so it gets its line.
    def make_context(self, *args, **kwargs):
        try:
            return super().make_context(*args, **kwargs)
        except KeyboardInterrupt:
            raise _CtrlC() from None

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            raise _CtrlC() from None

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _X.ClickException as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # `twoterm` alone: the help is printed, as Typer does
                sys.exit(exc.exit_code)
            ctx = getattr(exc, "ctx", None)
            hint = f" (see: {ctx.command_path} --help)" if ctx is not None else ""
            error_line(f"{exc.format_message()}{hint}")
            sys.exit(2 if isinstance(exc, _X.UsageError) else exc.exit_code)
        except ABORTS as exc:  # a prompt's Ctrl-C or end of input (twoterm has none today)
            if isinstance(exc.__context__, KeyboardInterrupt):
                _say_interrupted()
                sys.exit(130)
            error_line("aborted", "interrupted:", "yellow")
            sys.exit(1)
        except (_CtrlC, KeyboardInterrupt):
            _say_interrupted()
            sys.exit(130)
        except SystemExit as exc:
            # Rich and typer both turn a closed stdout into SystemExit(1), raised while handling the BrokenPipeError.
            if _broken_pipe(exc):
                _quiet_pipe()
                sys.exit(BROKEN_PIPE_EXIT)
            raise
        except OSError as exc:
            if _broken_pipe(exc):
                _quiet_pipe()
                sys.exit(BROKEN_PIPE_EXIT)
            raise
        sys.exit(rv if isinstance(rv, int) else 0)


#: Set by the SIGINT handler :func:`run` installs: a Ctrl-C that arrives while a C extension is being
#: imported (a command's lazy import of numpy, matplotlib, MuJoCo) surfaces as that import's
#: ImportError, not as KeyboardInterrupt; this tells it apart from a bug.
SIGINT_SEEN = {"on": False}


def _on_sigint(signum, frame) -> None:
    SIGINT_SEEN["on"] = True
    raise KeyboardInterrupt


def run(app) -> None:
    """Run ``app`` as the console script: every ending is an exit status and at most one line on stderr."""
    import signal

    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not where SIGINT is ignored (a background job)
        signal.signal(signal.SIGINT, _on_sigint)
    try:
        try:
            app()
            code = 0
        except SystemExit as exc:
            code = exc.code
        # Output still buffered when the command returned: flush it here, where a closed pipe can still end quietly.
        sys.stdout.flush()
    except KeyboardInterrupt:
        _say_interrupted()
        code = 130
    except TwotermError as exc:  # the library's own error, reaching here only from a command without handles_errors
        error_line(str(exc))
        code = 2
    except BaseException as exc:
        if _broken_pipe(exc):
            _quiet_pipe()
            code = BROKEN_PIPE_EXIT
        elif SIGINT_SEEN["on"]:  # Ctrl-C, turned into another exception on its way up
            _say_interrupted()
            code = 130
        else:
            code = _bug(exc)
    # The command is over: a Ctrl-C during the interpreter's teardown (flushing, atexit) would otherwise end the
    # process by SIGINT itself (exit -2) with a traceback, after the command already gave its answer.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(code)


def _bug(exc: BaseException) -> int:
    """Report an exception that is not twoterm's own in one line (the traceback too when debugging); return 1."""
    import traceback

    debug = DEBUG["on"] or os.environ.get("TWOTERM_DEBUG", "") not in ("", "0")
    try:
        if debug:
            traceback.print_exception(exc)
        hint = "" if debug else " (TWOTERM_DEBUG=1 or twoterm --debug shows the traceback)"
        error_line(f"this is a bug in twoterm, please report it: {type(exc).__name__}: {exc}{hint}")
    except BaseException:
        pass
    return 1
