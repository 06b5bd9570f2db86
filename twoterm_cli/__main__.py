"""``python -m twoterm_cli`` and the ``twoterm`` console script.

The command line's own module takes a moment to import; Ctrl-C in that moment
is one line and exit 130 as everywhere else, not a traceback.
"""

import sys


def main() -> None:
    """Import the command line and run it."""
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted: stopped by Ctrl-C\n")
        sys.exit(130)
    cli_main()


if __name__ == "__main__":
    main()
