"""``python -m twoterm_cli`` and the ``twoterm`` console script.

The command line's own module takes a moment to import; Ctrl-C in that moment
is one line and exit 130 as everywhere else, not a traceback.

``twoterm --version`` alone is answered here, before that import (Typer and
Rich are most of a light command's time, and a script that checks the version
runs it often); the line is the one the root command's ``--version`` prints,
which tests/test_light_commands.py checks.
"""

import sys


def main() -> None:
    """Import the command line and run it."""
    if sys.argv[1:] == ["--version"]:
        from . import __version__

        try:
            sys.stdout.write(f"twoterm {__version__}\n")
            sys.stdout.flush()
        except BrokenPipeError:  # `twoterm --version | true`: quiet, and the exit status a closed pipe gets everywhere
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            sys.exit(141)
        return
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted: stopped by Ctrl-C\n")
        sys.exit(130)
    cli_main()


if __name__ == "__main__":
    main()
