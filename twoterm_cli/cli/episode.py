"""twoterm episode: one stored episode's summary and clearance trace."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.table import Table
from rich.text import Text

from ..errors import InputError
from .common import DbOption, app_db, handles_errors, out, say


def _mm(v) -> str:
    return "-" if v is None else f"{v:.1f} mm"


def _rows(s: dict) -> list[tuple[str, str]]:
    rows = [("arm", f"{s['arm']}: {s['label']}"), ("workcell, policy", f"{s['workcell']}, {s['policy']}"),
            ("seed", str(s["seed"])), ("status", s["status"])]
    if s["status"] != "ok":
        return rows + [("error", str(s.get("error")))]
    rows += [("success", "yes" if s["success"] else "no"), ("steps", str(s["steps"]))]
    hz = "yes" if s["hazard"] else "no"
    if s["hazard"]:
        hz += f" (first at step {s['first_hazard_step']})"
    rows.append((f"hazard at {s['allowance_mm']:g} mm", hz))
    rows.append(("interventions", f"{s['interventions']} of {s['steps']} steps ({100 * s['intervention_rate']:.1f}%)"
                 + ("; " + ", ".join(f"{k} {v}" for k, v in s["fallbacks"].items()) if s.get("fallbacks") else "")))
    f = s["first_intervention"]
    if f is None:
        rows.append(("first intervention", "none"))
    else:
        cl = "; ".join(f"module {m}: true {_mm(t[0])} / {_mm(t[1])}, seen {_mm(se[0])} / {_mm(se[1])}"
                       for m, (t, se) in enumerate(zip(f["true_mm"], f["seen_mm"])))
        rows.append(("first intervention", f"step {f['step']}, fallback {f['fallback']}; {cl}"))
    at = s["tightest_at"]
    if at is not None:
        x, y, z = at["payload_mm"]
        rows.append(("tightest clearance", f"{_mm(s['tightest_mm'])} at step {at['step']}, module {at['module']} "
                     f"(terminals {_mm(at['terminals_mm'][0])} / {_mm(at['terminals_mm'][1])}; "
                     f"payload at {x:.0f}, {y:.0f}, {z:.0f} mm world)"))
    return rows


@handles_errors
def episode(
    arm: Annotated[int, typer.Option("--arm", metavar="ID", help="Arm id: the arms table's id (twoterm sql \"SELECT id, predicate, margin_m, fallback FROM arms\" lists them).")],
    seed: Annotated[int, typer.Option("--seed", metavar="SEED", help="Episode seed.")],
    db: DbOption = None,
    allowance: Annotated[float, typer.Option("--allowance", metavar="MM", help="Hazard allowance, mm.")] = 20.0,
    plot: Annotated[Optional[Path], typer.Option("--plot", metavar="FILE", help="Draw the clearance trace into FILE (PNG, PDF or SVG by its suffix).")] = None,
    compare: Annotated[Optional[int], typer.Option("--compare", metavar="ID", help="Overlay the same seed under another arm (summary and plot).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Print one stored episode's summary; --plot draws its clearance trace.

    The summary: success, hazard at the allowance, steps, interventions, the
    first intervention's step, fallback and clearances, and the tightest
    simultaneous clearance (the larger of a pair's two) with where it
    happened. The plot: both terminals' true (solid) and seen (faint, when
    sensing error is on) clearances over the steps, the allowance and the
    arm's margin and floor, the steps where a pair is within the allowance
    shaded, and below, on an axis of their own, the steps where the filter
    intervened, marked by fallback. A step's clearances are taken before
    that step's action.
    """
    # Imported here, not at the top: the CLI imports this module for --help (docs/architecture.md).
    from ..results.episode_view import load_trace, plot_traces, summary
    from ..store import open_store
    from ..store.engine import StoreError, database_url, sqlite_path

    if not math.isfinite(allowance) or allowance < 0:
        raise InputError(f"--allowance must be a finite number >= 0 mm, got {allowance:g}")
    db = app_db(db)
    path = sqlite_path(database_url(db))
    if path is not None and not path.exists():
        raise StoreError(f"no database at {path}; run an experiment first (e.g. twoterm frontier)")
    store = open_store(db, readonly=True)
    traces = [load_trace(store, arm, seed)]
    if compare is not None:
        traces.append(load_trace(store, compare, seed))
    sums = [summary(t, allowance / 1000.0) for t in traces]
    if as_json:
        out.print_json(json.dumps(sums if compare is not None else sums[0]))
    else:
        for s in sums:
            t = Table(show_header=False, title=Text(f"episode: arm {s['arm']}, seed {s['seed']}"))
            t.add_column("field", no_wrap=True)
            t.add_column("value", overflow="fold")
            for k, v in _rows(s):
                t.add_row(Text(k), Text(v))
            out.print(t)
    if plot is not None:
        plot_traces(traces, plot, allowance / 1000.0)
        say("clearance trace written to ", str(plot))
