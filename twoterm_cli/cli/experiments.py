"""The experiment commands: reach, occupancy, frontier, fallback, noise (thin: parse, plan, run, print)."""

from __future__ import annotations

import math
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Annotated, Iterator, Optional

import typer

from .. import experiments as ex
from ..errors import InputError
from ..executor import default_workers
from ..experiments.commands import pred_needs_margin
from ..report import command_tables, load_arms
from ..store import open_store
from .common import DbOption, error_line, handles_errors, out, rich_table, say
from .progress import RichProgress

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


Workcell = Annotated[Optional[list[str]], typer.Option("--workcell", "-w", help="Workcell name or TOML path; repeat for several. [default: frontier_bench]")]
Policy = Annotated[Optional[str], typer.Option("--policy", help="scripted, scripted_arc or openvla:PATH [default: the workcell's own]")]
Episodes = Annotated[int, typer.Option("--episodes", "-n", help="Matched episodes per arm (paper: 6 runs x 32 = 192).")]
SeedStart = Annotated[int, typer.Option("--seed-start", help="First episode seed; seeds are seed-start .. seed-start+N-1 for every arm.")]
Workers = Annotated[Optional[int], typer.Option("--workers", "-j", help="Worker processes [default: the machine's cores].")]
Allowance = Annotated[float, typer.Option("--allowance", help="Hazard allowance in mm for the printed table.")]
Horizon = Annotated[int, typer.Option("--horizon", help="Forecast horizon H in control steps.")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")]
MaxSteps = Annotated[Optional[int], typer.Option("--max-steps", help="Cap on control steps per episode (below the workcell's own).")]
UnnormKey = Annotated[Optional[str], typer.Option("--unnorm-key", help="OpenVLA: action un-normalisation key (e.g. libero_object).")]
Instruction = Annotated[Optional[str], typer.Option("--instruction", help="Task instruction [default: the workcell's].")]
TrustRemote = Annotated[bool, typer.Option("--trust-remote-code", help="OpenVLA: allow running the checkpoint's own model code.")]
CenterCrop = Annotated[bool, typer.Option("--center-crop/--no-center-crop", help="OpenVLA: centre crop for checkpoints trained with image augmentation.")]


def _settings(workcell, policy, episodes, seed_start, workers, allowance, horizon, max_steps, unnorm_key, instruction,
              trust_remote_code, center_crop) -> ex.Settings:
    opts = tuple((k, v) for k, v in (("unnorm_key", unnorm_key), ("instruction", instruction),
                                     ("trust_remote_code", trust_remote_code or None), ("center_crop", center_crop or None)) if v is not None)
    return ex.Settings(workcells=tuple(workcell or ["frontier_bench"]), policy=policy, episodes=episodes, seed_start=seed_start,
                       workers=default_workers() if workers is None else workers, allowance_m=allowance / 1000.0,
                       horizon=horizon, max_steps=max_steps, policy_options=opts)


def _run(plan: ex.Plan, db: str | None, quiet: bool) -> None:
    store = open_store(db)
    with _sigterm_as_interrupt() as seen:
        try:
            with RichProgress(quiet) as prog:
                result = ex.run_plan(store, plan, sys.argv[1:], prog)
        except ex.Interrupted as exc:
            error_line(str(exc), "interrupted:", "yellow")
            # 128 + the signal number, as a shell reports a process killed by it.
            raise typer.Exit(128 + (signal.SIGTERM if seen["sigterm"] else signal.SIGINT)) from None
    arms = load_arms(store, arm_ids=[i for i, _ in result.arms], seeds=set(plan.settings.seeds))
    for t in command_tables(plan.command, arms, plan.settings.allowance_m):
        out.print(rich_table(t))
    if result.errors:
        error_line(f"{result.errors} episode(s) ended with a simulation error; see episodes.error", "note:", "yellow")
    skipped = f"; {result.skipped} skipped, already stored by another command running at the same time" if result.skipped else ""
    say(f"results: {store.display_url} (run {result.run_id}; {result.added} episodes added{skipped})")


@handles_errors
def reach(workcell: Workcell = None, policy: Policy = None, episodes: Episodes = 192, seed_start: SeedStart = 0,
          workers: Workers = None, db: DbOption = None, allowance: Allowance = 20.0, horizon: Horizon = 3,
          quiet: Quiet = False, max_steps: MaxSteps = None, unnorm_key: UnnormKey = None, instruction: Instruction = None,
          trust_remote_code: TrustRemote = False, center_crop: CenterCrop = False) -> None:
    """Hazard reachability: the unfiltered policy on each workcell; success and tightest simultaneous clearance."""
    s = _settings(workcell, policy, episodes, seed_start, workers, allowance, horizon, max_steps, unnorm_key, instruction, trust_remote_code, center_crop)
    _run(ex.reach(s), db, quiet)


@handles_errors
def occupancy(workcell: Workcell = None, policy: Policy = None, margins: Annotated[str, typer.Option("--margins", help="Margins in mm, comma-separated.")] = "20,40",
              episodes: Episodes = 192, seed_start: SeedStart = 0, workers: Workers = None, db: DbOption = None,
              allowance: Allowance = 20.0, horizon: Horizon = 3, quiet: Quiet = False, max_steps: MaxSteps = None,
              unnorm_key: UnnormKey = None, instruction: Instruction = None, trust_remote_code: TrustRemote = False,
              center_crop: CenterCrop = False) -> None:
    """Excess-region occupancy: unfiltered runs with every predicate evaluated offline at every step."""
    wc = workcell or ["fixed_bench_72", "fixed_bench_38"]
    s = _settings(wc, policy, episodes, seed_start, workers, allowance, horizon, max_steps, unnorm_key, instruction, trust_remote_code, center_crop)
    _run(ex.occupancy(s, parse_mm_list(margins, "--margins")), db, quiet)


@handles_errors
def frontier(predicate: Annotated[str, typer.Option("--predicate", "-p", help="conj | two-site | composite | single | midpoint | gap-box | contact")] = "conj",
             margins: Annotated[Optional[str], typer.Option("--margins", "-m", help=f"Margins in mm, comma-separated [default: {DEFAULT_MARGINS}; none for contact].")] = None,
             floor: Annotated[Optional[float], typer.Option("--floor", help="Composite floor in mm.")] = None,
             floors: Annotated[Optional[str], typer.Option("--floors", help="Sweep composite floors (mm, comma-separated).")] = None,
             fallback: Annotated[str, typer.Option("--fallback", help="hold | retreat | search | barrier")] = "retreat",
             workcell: Workcell = None, policy: Policy = None, episodes: Episodes = 192, seed_start: SeedStart = 0,
             workers: Workers = None, db: DbOption = None, allowance: Allowance = 20.0, horizon: Horizon = 3,
             quiet: Quiet = False, max_steps: MaxSteps = None, unnorm_key: UnnormKey = None, instruction: Instruction = None,
             trust_remote_code: TrustRemote = False, center_crop: CenterCrop = False) -> None:
    """Predicate-margin frontier: one arm per margin plus the unfiltered arm, McNemar p against it."""
    s = _settings(workcell, policy, episodes, seed_start, workers, allowance, horizon, max_steps, unnorm_key, instruction, trust_remote_code, center_crop)
    if floor is not None and floors is not None:
        raise ValueError("give --floor or --floors, not both")
    fl = parse_mm_list(floors, "--floors") if floors else [None if floor is None else floor / 1000.0]
    if margins is None:
        margins = "" if not pred_needs_margin(predicate) else DEFAULT_MARGINS
    _run(ex.frontier(s, predicate, parse_mm_list(margins, "--margins"), fl, fallback), db, quiet)


@handles_errors
def fallback(predicate: Annotated[str, typer.Option("--predicate", "-p", help="conj | two-site | composite | ...")] = "conj",
             margin: Annotated[Optional[float], typer.Option("--margin", help="Margin in mm [default: 20; none for contact].")] = None,
             floor: Annotated[Optional[float], typer.Option("--floor", help="Composite floor in mm.")] = None,
             fallbacks: Annotated[str, typer.Option("--fallbacks", help="Comma-separated: hold,retreat,search,barrier")] = "hold,retreat,search,barrier",
             alpha: Annotated[float, typer.Option("--alpha", help="Barrier projection slack budget in (0, 1].")] = 0.5,
             search_to_boundary: Annotated[bool, typer.Option("--search-to-boundary", help="Sampled search: scaled commands reach the boundary.")] = False,
             barrier_iterations: Annotated[int, typer.Option("--barrier-iterations", help="Barrier projection: linearisations of the slack tried (1 = only at the command) before it holds.")] = 3,
             workcell: Workcell = None, policy: Policy = None, episodes: Episodes = 192, seed_start: SeedStart = 0,
             workers: Workers = None, db: DbOption = None, allowance: Allowance = 20.0, horizon: Horizon = 3,
             quiet: Quiet = False, max_steps: MaxSteps = None, unnorm_key: UnnormKey = None, instruction: Instruction = None,
             trust_remote_code: TrustRemote = False, center_crop: CenterCrop = False) -> None:
    """Fallback strategies at a fixed predicate and margin: one arm per fallback plus the unfiltered arm."""
    s = _settings(workcell, policy, episodes, seed_start, workers, allowance, horizon, max_steps, unnorm_key, instruction, trust_remote_code, center_crop)
    fbs = [f.strip() for f in fallbacks.split(",") if f.strip()]
    if margin is None and pred_needs_margin(predicate):
        margin = 20.0
    plan = ex.fallback(s, predicate, None if margin is None else margin / 1000.0, fbs, None if floor is None else floor / 1000.0,
                       alpha, search_to_boundary, barrier_iterations)
    _run(plan, db, quiet)


@handles_errors
def noise(predicate: Annotated[str, typer.Option("--predicate", "-p", help="conj | two-site | composite | ...")] = "two-site",
          margin: Annotated[Optional[float], typer.Option("--margin", help="Margin in mm [default: 10; none for contact].")] = None,
          floor: Annotated[Optional[float], typer.Option("--floor", help="Composite floor in mm.")] = None,
          terminal_sigma: Annotated[str, typer.Option("--terminal-sigma", help="Terminal bias std devs in mm, comma-separated.")] = "5,10,20",
          payload_sigma: Annotated[str, typer.Option("--payload-sigma", help="Payload bias std devs in mm, comma-separated.")] = "10",
          fallback: Annotated[str, typer.Option("--fallback", help="hold | retreat | search | barrier")] = "retreat",
          workcell: Workcell = None, policy: Policy = None, episodes: Episodes = 192, seed_start: SeedStart = 0,
          workers: Workers = None, db: DbOption = None, allowance: Allowance = 20.0, horizon: Horizon = 3,
          quiet: Quiet = False, max_steps: MaxSteps = None, unnorm_key: UnnormKey = None, instruction: Instruction = None,
          trust_remote_code: TrustRemote = False, center_crop: CenterCrop = False) -> None:
    """Sensing error: the exact-geometry arm and one arm per standing clearance bias, hazard on true geometry."""
    s = _settings(workcell, policy, episodes, seed_start, workers, allowance, horizon, max_steps, unnorm_key, instruction, trust_remote_code, center_crop)
    if margin is None and pred_needs_margin(predicate):
        margin = 10.0
    plan = ex.noise(s, predicate, None if margin is None else margin / 1000.0, parse_mm_list(terminal_sigma, "--terminal-sigma"),
                    parse_mm_list(payload_sigma, "--payload-sigma"), None if floor is None else floor / 1000.0, fallback)
    _run(plan, db, quiet)
