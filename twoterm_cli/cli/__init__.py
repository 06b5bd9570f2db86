"""The twoterm command line: thin Typer commands over the library."""

from __future__ import annotations

from typing import Annotated

import typer

from .. import __version__
from . import richhelp
from .common import APP, AppOptions, DbOption, QuietOption
from .helptext import TwotermGroup, tidy
from .lazy import Entry, LazyGroup

# Typer imports typer.rich_utils only when it draws help or an error: from then on, without rich.markdown
# and rich.traceback, which twoterm's help never draws (cli/richhelp.py).
richhelp.install()

#: Every command, in --help order: name, "module:attribute" (a function or a Typer sub-app) and its --help line,
#: the first paragraph of its own help (cli/lazy.py: a command's module is imported only when it runs).
COMMANDS = (
    Entry("reach", "experiments:reach",
          "Hazard reachability: the unfiltered policy on each workcell; success and tightest simultaneous clearance."),
    Entry("occupancy", "experiments:occupancy",
          "Excess-region occupancy: unfiltered runs, every predicate evaluated offline at every step."),
    Entry("frontier", "experiments:frontier",
          "Predicate-margin frontier: one arm per margin plus the unfiltered arm, McNemar p against it."),
    Entry("fallback", "experiments:fallback",
          "Fallback strategies at a fixed predicate and margin: one arm per fallback plus the unfiltered arm."),
    Entry("noise", "experiments:noise",
          "Sensing error: the exact-geometry arm and one arm per standing clearance bias, hazard on true geometry."),
    Entry("study", "study:study",
          "Run a study: every experiment of a protocol, validated first, as one resumable run; then the report."),
    Entry("report", "report:report",
          "Print the paper's tables from the database; --out DIR also writes DIR/index.html, Markdown, CSV, LaTeX and figures."),
    Entry("claims", "claims:claims",
          "Check each claim against the stored episodes: the paper's value, this database's with its 95% interval and test, a verdict."),
    Entry("power", "power:power",
          "Print how many matched episodes McNemar's exact test needs to detect a difference D."),
    Entry("sql", "sql:sql",
          "Run one read-only SQL statement and print its rows as they come; writing statements are refused."),
    Entry("render", "render:render",
          "Re-simulate one stored episode with an offscreen camera and write an MP4 with the filter's decisions overlaid."),
    Entry("episode", "episode:episode",
          "Print one stored episode's summary; --plot draws its clearance trace."),
    Entry("export", "export:export",
          "Write every stored episode as one row: the arm's labels and parameters, outcome, hazard and cost at the allowance."),
    Entry("compare", "compare:compare",
          "Compare two databases arm by arm: identical episodes, discordant outcomes, McNemar's exact p, a verdict."),
    Entry("workcells", "workcells:app",
          "List the built-in workcells, show one (parameters, derived geometry, warnings), or start your own from a template."),
    Entry("db", "db:app", "Create, upgrade and inspect the results database."),
    Entry("policy", "policy:app",
          "Train a behaviour-cloning policy from the scripted policy's demos, or show a checkpoint."),
)


class RootGroup(LazyGroup, TwotermGroup):
    """The root command: TwotermGroup's help and errors, its commands loaded from :data:`COMMANDS` when they run."""

    entries = COMMANDS

    def finish(self, cmd) -> None:
        tidy(cmd)  # what TwotermGroup does to the commands it is built with


app = typer.Typer(
    name="twoterm",
    help="Runtime safety filters around two-terminal hazards: run simulated experiments, store every step, report.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=RootGroup,
)
RootGroup.pretty_exceptions_short = app.pretty_exceptions_short


def _version(value: bool) -> None:
    if value:
        typer.echo(f"twoterm {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    db: DbOption = None,
    quiet: QuietOption = False,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, metavar="", help="Print the version and exit.")] = False,
    debug: Annotated[bool, typer.Option("--debug", metavar="",
                                        help="On an unexpected error (a bug in twoterm), print its traceback too (as TWOTERM_DEBUG=1 does).")] = False,
) -> None:
    """twoterm: experiments on predicate, margin and fallback of a runtime filter.

    Lengths are millimetres on the command line and in reports, metres in the
    database (columns named *_m). --db and --quiet work before the command
    (twoterm --db X frontier) or after it (twoterm frontier --db X).
    """
    ctx.obj = AppOptions(db=db, quiet=quiet)
    APP.set(ctx.obj)
    from .helptext import DEBUG

    DEBUG["on"] = debug


def main() -> None:
    """Run the twoterm command line: every ending is an exit status and at most one line on stderr (cli/helptext.py)."""
    from .helptext import run

    run(app)
