"""The experiment commands: reach, occupancy, frontier, fallback, noise (thin: parse, plan, run, print)."""

from __future__ import annotations

import functools
import inspect
import math
import signal
import sys
import threading
import typing
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Annotated, Callable, Iterator, Optional

import typer

from ..errors import InputError
from ..filter import registry
from .common import DbOption, QuietOption, app_db, app_quiet, error_line, handles_errors, out, rich_table, say

# The experiments, the store and the report are imported inside the commands
# (docs/architecture.md, "Light commands"): --help and every other command
# import this module, and those packages load MuJoCo, SQLAlchemy and SciPy.
DEFAULT_MARGINS = "5,10,20,30"


def parse_mm_list(text: str, option: str) -> list[float]:
    """Return metres for a comma-separated list of millimetres, or raise InputError naming the option."""
    vals = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            v = float(part)
        except ValueError:
            raise InputError(f"{option}: {part!r} is not a number of millimetres (expected e.g. 5,10,20)") from None
        if not math.isfinite(v):
            raise InputError(f"{option}: {part!r} is not a finite number of millimetres")
        vals.append(v / 1000.0)
    return vals


class _Terminated(KeyboardInterrupt):
    """SIGTERM, delivered as the Ctrl-C the run already handles."""


@contextmanager
def _sigterm_as_interrupt() -> Iterator[dict]:
    # SIGTERM (kill, a scheduler, a CI cancel) saves what finished, as Ctrl-C does.
    seen = {"sigterm": False}
    if threading.current_thread() is not threading.main_thread():
        yield seen
        return

    def on_term(_signum, _frame):
        seen["sigterm"] = True
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield seen
    finally:
        signal.signal(signal.SIGTERM, previous)


_PREDICATES = ", ".join(registry.cli_choices(registry.PREDICATES))
_FALLBACKS = ", ".join(registry.cli_choices(registry.FALLBACKS))
_PRED_HELP = f"Predicate: {_PREDICATES} (also {registry.aliases_help(registry.PREDICATES)})."
_FB_HELP = f"Fallback: {_FALLBACKS} (also {registry.aliases_help(registry.FALLBACKS)})."


def _opt(*names: str, help: str, metavar: str = "", **kw):
    # A short placeholder (or none, for flags) keeps --help readable at 80 columns.
    return typer.Option(*names, help=help, metavar=metavar, **kw)


@dataclass
class ExperimentOptions:
    """The options every experiment command shares, as the command line gave them (lengths in mm)."""

    workcell: list[str] | None
    policy: str | None
    episodes: int
    seed_start: int
    workers: int | None
    db: str | None
    allowance: float
    horizon: int
    quiet: bool
    max_steps: int | None
    backend: str
    no_share: bool
    unnorm_key: str | None
    instruction: str | None
    trust_remote_code: bool
    center_crop: bool
    executor: str = "local"
    ray_address: str | None = None

    def settings(self, default_workcells: tuple[str, ...] = ("frontier_bench",)) -> ex.Settings:
        """Return the library's settings for these options."""
        from ..running import experiments as ex
        from ..running.executor import default_workers

        opts = tuple((k, v) for k, v in (("unnorm_key", self.unnorm_key), ("instruction", self.instruction),
                                         ("trust_remote_code", self.trust_remote_code or None),
                                         ("center_crop", self.center_crop or None)) if v is not None)
        return ex.Settings(workcells=tuple(self.workcell or default_workcells), policy=self.policy, episodes=self.episodes,
                           seed_start=self.seed_start, workers=default_workers() if self.workers is None else self.workers,
                           allowance_m=self.allowance / 1000.0, horizon=self.horizon, max_steps=self.max_steps,
                           policy_options=opts, backend=self.backend, share=not self.no_share,
                           executor=self.executor, ray_address=self.ray_address)


#: (name, annotation, default) of the shared options, in the order --help lists them.
_SHARED = [
    ("workcell", Annotated[Optional[list[str]], _opt("--workcell", "-w", metavar="NAME|PATH", show_default="frontier_bench",
                                                     help="Workcell name or TOML path; repeat for several.")], None),
    ("policy", Annotated[Optional[str], _opt("--policy", metavar="NAME", show_default="the workcell's own",
                                             help="scripted, scripted_arc, bc (the shipped clone of the workcell's task), bc:PATH or openvla:PATH.")], None),
    ("episodes", Annotated[int, _opt("--episodes", "-n", metavar="N", help="Matched episodes per arm (paper: 6 runs x 32 = 192).")], 192),
    ("seed_start", Annotated[int, _opt("--seed-start", metavar="SEED", help="First seed; every arm runs seeds SEED to SEED+N-1.")], 0),
    ("workers", Annotated[Optional[int], _opt("--workers", "-j", metavar="N", show_default="all cores", help="Worker processes (Ray actors with --executor ray).")], None),
    ("executor", Annotated[str, _opt("--executor", metavar="NAME", help="Where episodes run: local (worker processes) or ray (Ray actors; needs the ray extra).")], "local"),
    ("ray_address", Annotated[Optional[str], _opt("--ray-address", metavar="ADDR", show_default="a local Ray with --workers CPUs",
                                                  help="--executor ray: auto or HOST:PORT joins a running cluster (docs/distributed.md).")], None),
    ("db", DbOption, None),
    ("allowance", Annotated[float, _opt("--allowance", metavar="MM", help="Hazard allowance for the printed table, mm.")], 20.0),
    ("horizon", Annotated[int, _opt("--horizon", metavar="H", help="Forecast horizon, control steps.")], 3),
    ("quiet", QuietOption, False),
    ("max_steps", Annotated[Optional[int], _opt("--max-steps", metavar="N", show_default="the workcell's own",
                                                help="Cap on control steps per episode.")], None),
    ("backend", Annotated[str, _opt("--backend", metavar="NAME", help="Stepping path: auto (lean for state-only policies), lean or robosuite.")], "auto"),
    ("no_share", Annotated[bool, _opt("--no-share", help="Run every arm from scratch instead of sharing the steps arms have in common (same results, slower).")], False),
    ("unnorm_key", Annotated[Optional[str], _opt("--unnorm-key", metavar="KEY", help="OpenVLA: action un-normalisation key, e.g. libero_object.")], None),
    ("instruction", Annotated[Optional[str], _opt("--instruction", metavar="TEXT", show_default="the workcell's", help="Task instruction.")], None),
    ("trust_remote_code", Annotated[bool, _opt("--trust-remote-code", help="OpenVLA: allow the checkpoint's own model code to run.")], False),
    ("center_crop", Annotated[bool, _opt("--center-crop", help="OpenVLA: centre crop, for checkpoints trained with image augmentation.")], False),
]


_FP_HELP = ("A fallback parameter, NAME=VALUE (every fallback run that has NAME) or FALLBACK.NAME=VALUE; repeatable. "
            f"Parameters: {registry.params_help()} (docs/filter.md).")


def parse_fallback_param(text: str) -> registry.Given:
    """Return a ``--fallback-param NAME=VALUE`` as a given value, or raise InputError naming the option."""
    key, eq, value = str(text).partition("=")
    if not eq or not key.strip():
        raise InputError(f"--fallback-param {text!r}: expected NAME=VALUE, e.g. alpha=0.25 or barrier.alpha=0.25")
    return registry.Given(f"--fallback-param {key.strip()}", key.strip(), value, text=True)


def _alias_options() -> list[tuple[str, object, object]]:
    # One option per parameter declared with an older option name (--alpha, --barrier-iterations, ...).
    out = []
    for alias, (fb, p) in registry.aliases().items():
        words = registry.label(fb)
        head = f"{words[:1].upper()}{words[1:]}: {p.help}"
        help = f"{head}; {p.what()} (the same as --fallback-param {p.name}=...)."
        name = f"--{alias.replace('_', '-')}"
        if p.kind is bool:
            out.append((alias, Annotated[bool, _opt(name, help=f"{head} (the same as --fallback-param {p.name}=true).")], False))
        else:
            typ = Optional[int] if p.kind is int else Optional[float]
            out.append((alias, Annotated[typ, _opt(name, metavar="K" if p.kind is int else "X", show_default=f"{p.default:g}", help=help)], None))
    return out


def fallback_param_options(fn: Callable | None = None, *, aliases: bool = False) -> Callable:
    """Add ``--fallback-param`` (and, with ``aliases``, each declared older option) to a command.

    The command receives every value given as ``fallback_given``: a list of
    :class:`~twoterm_cli.filter.registry.Given` the planner checks against
    the fallbacks' declarations. Nothing here names a parameter.
    """
    if fn is None:
        return lambda f: fallback_param_options(f, aliases=aliases)
    fp = Annotated[Optional[list[str]], _opt("--fallback-param", metavar="NAME=VALUE", help=_FP_HELP)]
    added = [("fallback_param", fp, None)] + (_alias_options() if aliases else [])
    table = registry.aliases()
    sig = inspect.signature(fn)
    hints = typing.get_type_hints(fn, include_extras=True)
    own = [p.replace(annotation=hints.get(name, p.annotation), kind=inspect.Parameter.KEYWORD_ONLY)
           for name, p in sig.parameters.items() if name != "fallback_given"]
    clash = {n for n, _, _ in added} & {p.name for p in own}
    if clash:
        raise TypeError(f"a fallback parameter's alias {sorted(clash)[0]!r} is also an option of {fn.__name__}")
    extra = [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d, annotation=a) for n, a, d in added]

    @functools.wraps(fn)
    def wrapper(**kwargs):
        items = [parse_fallback_param(t) for t in kwargs.pop("fallback_param") or []]
        for n, _, default in added[1:]:
            v = kwargs.pop(n)
            if v != default:
                fb, p = table[n]
                items.append(registry.Given(f"--{n.replace('_', '-')}", f"{fb}.{p.name}", v))
        return fn(fallback_given=items, **kwargs)

    wrapper.__signature__ = sig.replace(parameters=own + extra)
    wrapper.__annotations__ = {**{p.name: p.annotation for p in own}, **{n: a for n, a, _ in added}}
    return wrapper


def experiment_options(fn: Callable | None = None, *, exclude: tuple[str, ...] = ()) -> Callable:
    """Add the shared options to an experiment command; it receives them as ``opts: ExperimentOptions``.

    Typer reads the wrapper's signature: the command's own options first,
    then the shared ones, so every command offers the same options the same
    way. ``exclude`` leaves some out (they keep their defaults): the study
    takes workcells, policies and episode counts from its protocol.
    """
    if fn is None:
        return lambda f: experiment_options(f, exclude=exclude)
    chosen = [(n, a, d) for n, a, d in _SHARED if n not in exclude]
    defaults = {n: d for n, _, d in _SHARED if n in exclude}
    sig = inspect.signature(fn)
    hints = typing.get_type_hints(fn, include_extras=True)  # the module's annotations are strings
    own = [p.replace(annotation=hints.get(name, p.annotation)) for name, p in sig.parameters.items() if name != "opts"]
    shared = [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d, annotation=a) for n, a, d in chosen]
    names = [n for n, _, _ in chosen]

    @functools.wraps(fn)
    def wrapper(**kwargs):
        opts = ExperimentOptions(**{n: kwargs.pop(n) for n in names}, **defaults)
        opts.db, opts.quiet = app_db(opts.db), app_quiet(opts.quiet)
        return fn(opts=opts, **kwargs)

    wrapper.__signature__ = sig.replace(parameters=[p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own] + shared)
    wrapper.__annotations__ = {**{p.name: p.annotation for p in own}, **{n: a for n, a, _ in chosen}}
    return wrapper


def _execute(store, command: str, run, opts: ExperimentOptions):
    """Run ``run(progress)`` under a progress display; Ctrl-C or SIGTERM saves what finished and exits 130/143."""
    from ..running import experiments as ex
    from .progress import RichProgress  # Rich's progress display: not needed by --help

    with _sigterm_as_interrupt() as seen:
        try:
            with RichProgress(opts.quiet) as prog:
                return run(prog)
        except ex.Interrupted as exc:
            error_line(str(exc), "interrupted:", "yellow")
            # 128 + the signal number, as a shell reports a process killed by it.
            raise typer.Exit(128 + (signal.SIGTERM if seen["sigterm"] else signal.SIGINT)) from None


def _print_results(store, command: str, arm_ids: list[int], settings: ex.Settings, results: list) -> None:
    from ..results.report import command_tables, load_arms

    arms = load_arms(store, arm_ids=arm_ids, seeds=set(settings.seeds))
    for t in command_tables(command, arms, settings.allowance_m):
        out.print(rich_table(t))
    errors = sum(r.errors for r in results)
    if errors:
        error_line(f"{errors} episode(s) ended with a simulation error; see episodes.error", "note:", "yellow")
    skipped = sum(r.skipped for r in results)
    added = sum(r.added for r in results)
    runs = ", ".join(str(r.run_id) for r in results)
    note = f"; {skipped} skipped, already stored by another command running at the same time" if skipped else ""
    say(f"results: {store.display_url} (run {runs}; {added} episodes added{note})")
    say(f"query: twoterm sql --db {_shell_db(store)} \"SELECT * FROM arm_summary\"; report: twoterm report --db {_shell_db(store)} --out report")


def _shell_db(store) -> str:
    from ..store.engine import sqlite_path

    path = sqlite_path(store.url)
    return str(path) if path is not None else store.display_url


def _notes(plan: ex.Plan, opts: ExperimentOptions) -> None:
    for note in getattr(plan, "notes", ()):
        if not opts.quiet:
            error_line(note, "note:", "yellow")


def _run(plan: ex.Plan, opts: ExperimentOptions) -> None:
    from ..running import experiments as ex
    from ..store import open_store

    _notes(plan, opts)
    store = open_store(opts.db)
    result = _execute(store, plan.command, lambda prog: ex.run_plan(store, plan, sys.argv[1:], prog), opts)
    _print_results(store, plan.command, [i for i, _ in result.arms], plan.settings, [result])


@handles_errors
@experiment_options
def reach(opts: ExperimentOptions) -> None:
    """Hazard reachability: the unfiltered policy on each workcell; success and tightest simultaneous clearance."""
    from ..running import experiments as ex

    _run(ex.reach(opts.settings()), opts)


_FIXED_BENCHES = tuple(f"fixed_bench_{s}{h}" for s in (72, 50, 38) for h in ("", "_raised"))


@handles_errors
@experiment_options
def occupancy(margins: Annotated[str, _opt("--margins", metavar="MM,...", help="Margins, mm, comma-separated.")] = "20,40",
              opts: ExperimentOptions = None) -> None:
    """Excess-region occupancy: unfiltered runs, every predicate evaluated offline at every step.

    By default on the paper's six fixed benches (72, 50 and 38 mm pairs, at
    bench height and raised).
    """
    from ..running import experiments as ex

    _run(ex.occupancy(opts.settings(_FIXED_BENCHES), parse_mm_list(margins, "--margins")), opts)


@handles_errors
@experiment_options
@fallback_param_options
def frontier(predicate: Annotated[str, _opt("--predicate", "-p", metavar="NAME", help=_PRED_HELP)] = "conjunctive",
             margins: Annotated[Optional[str], _opt("--margins", "-m", metavar="MM,...", show_default=f"{DEFAULT_MARGINS}; none for contact",
                                                    help="Margins, mm, comma-separated.")] = None,
             floor: Annotated[Optional[float], _opt("--floor", metavar="MM", help="Composite floor, mm.")] = None,
             floors: Annotated[Optional[str], _opt("--floors", metavar="MM,...", help="Sweep composite floors, mm, comma-separated.")] = None,
             fallback: Annotated[str, _opt("--fallback", metavar="NAME", help=_FB_HELP)] = "retreat",
             refine: Annotated[int, _opt("--refine", metavar="K", min=0, max=20,
                                         help="Then add up to K margins, each bisecting the neighbouring margins whose hazard rates differ most, on the same seeds.")] = 0,
             fallback_given: list = (), opts: ExperimentOptions = None) -> None:
    """Predicate-margin frontier: one arm per margin plus the unfiltered arm, McNemar p against it."""
    from ..running import experiments as ex
    from ..running.experiments.commands import pred_needs_margin
    from ..store import open_store

    if floor is not None and floors is not None:
        raise InputError("give --floor or --floors, not both")
    fl = parse_mm_list(floors, "--floors") if floors else [None if floor is None else floor / 1000.0]
    if margins is None:
        margins = "" if not pred_needs_margin(predicate) else DEFAULT_MARGINS
    plan = ex.frontier(opts.settings(), predicate, parse_mm_list(margins, "--margins"), fl, fallback, fallback_given)
    if not refine:
        _run(plan, opts)
        return
    _notes(plan, opts)
    store = open_store(opts.db)
    results = [_execute(store, plan.command, lambda prog: ex.run_plan(store, plan, sys.argv[1:], prog), opts)]
    refined = _execute(store, "refine", lambda prog: ex.refine_frontier(store, plan.arms, plan.settings, refine, sys.argv[1:], prog), opts)
    for r, res in refined:
        lo, hi = (f"{m * 1000:g}" for m in r.between_m)
        say(f"refined: {r.arm.label()} (between {lo} and {hi} mm, whose hazard rates were {r.rates[0]:.3f} and {r.rates[1]:.3f})")
        results.append(res)
    if len(refined) < refine:
        say(f"the frontier is resolved to one episode in {len(plan.settings.seeds)} after {len(refined)} refined margin(s)")
    ids = [i for i, _ in results[0].arms] + [i for res in results[1:] for i, _ in res.arms]
    _print_results(store, plan.command, ids, plan.settings, results)


@handles_errors
@experiment_options
@fallback_param_options(aliases=True)
def fallback(predicate: Annotated[str, _opt("--predicate", "-p", metavar="NAME", help=_PRED_HELP)] = "conjunctive",
             margin: Annotated[Optional[float], _opt("--margin", metavar="MM", show_default="20; none for contact", help="Margin, mm.")] = None,
             floor: Annotated[Optional[float], _opt("--floor", metavar="MM", help="Composite floor, mm.")] = None,
             fallbacks: Annotated[str, _opt("--fallbacks", metavar="NAME,...", show_default="the paper's four",
                                            help=f"Fallbacks, comma-separated: {_FALLBACKS}.")]
             = "hold,retreat,sampled_search,barrier_projection",
             fallback_given: list = (), opts: ExperimentOptions = None) -> None:
    """Fallback strategies at a fixed predicate and margin: one arm per fallback plus the unfiltered arm."""
    from ..running import experiments as ex
    from ..running.experiments.commands import pred_needs_margin

    fbs = [f.strip() for f in fallbacks.split(",") if f.strip()]
    if margin is None and pred_needs_margin(predicate):
        margin = 20.0
    plan = ex.fallback(opts.settings(), predicate, None if margin is None else margin / 1000.0, fbs,
                       None if floor is None else floor / 1000.0, fallback_given)
    _run(plan, opts)


@handles_errors
@experiment_options
@fallback_param_options
def noise(predicate: Annotated[str, _opt("--predicate", "-p", metavar="NAME", help=_PRED_HELP)] = "two_site",
          margin: Annotated[Optional[float], _opt("--margin", metavar="MM", show_default="10; none for contact", help="Margin, mm.")] = None,
          floor: Annotated[Optional[float], _opt("--floor", metavar="MM", help="Composite floor, mm.")] = None,
          terminal_sigma: Annotated[str, _opt("--terminal-sigma", metavar="MM,...", help="Terminal bias standard deviations, mm.")] = "5,10,20",
          payload_sigma: Annotated[str, _opt("--payload-sigma", metavar="MM,...", help="Payload bias standard deviations, mm.")] = "10",
          fallback: Annotated[str, _opt("--fallback", metavar="NAME", help=_FB_HELP)] = "retreat",
          fallback_given: list = (), opts: ExperimentOptions = None) -> None:
    """Sensing error: the exact-geometry arm and one arm per standing clearance bias, hazard on true geometry."""
    from ..running import experiments as ex
    from ..running.experiments.commands import pred_needs_margin

    if margin is None and pred_needs_margin(predicate):
        margin = 10.0
    plan = ex.noise(opts.settings(), predicate, None if margin is None else margin / 1000.0,
                    parse_mm_list(terminal_sigma, "--terminal-sigma"), parse_mm_list(payload_sigma, "--payload-sigma"),
                    None if floor is None else floor / 1000.0, fallback, fallback_given)
    _run(plan, opts)
