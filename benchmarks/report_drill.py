"""How long the report's episode tables (results/report/drill.py) take to build and how large they make index.html.

    python benchmarks/report_drill.py DB [--episodes 192] [--cap 20] [--allowance 20]

Measures on the database given (CPU seconds of this process, and wall
seconds): reading the arms, scoring every episode and drawing the traces
(``episode_drill``), and writing the HTML. Then it builds, in memory, the
page a study with ``--episodes`` episodes per arm would get: every arm's
rows repeated to that many seeds (same outcomes, new seed numbers) and as
many traces as the cap allows at the measured share of linked episodes,
each a real trace of this database; it writes that page's HTML for real
(time and bytes) and adds the trace drawing time scaled from the measured
per-trace cost. Nothing is written to the database.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from twoterm_cli.results.report import load_arms
from twoterm_cli.results.report.drill import TRACE_CAP, EpisodeDrill, episode_drill
from twoterm_cli.store import open_store


def _clock():
    return time.process_time(), time.perf_counter()


def _since(t0):
    c, w = _clock()
    return c - t0[0], w - t0[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("db")
    ap.add_argument("--episodes", type=int, default=192, help="episodes per arm of the study extrapolated to")
    ap.add_argument("--cap", type=int, default=TRACE_CAP)
    ap.add_argument("--allowance", type=float, default=20.0, help="hazard allowance, mm")
    args = ap.parse_args()
    store = open_store(args.db, readonly=True)
    t = _clock()
    arms = load_arms(store)
    load = _since(t)
    t = _clock()
    d = episode_drill(store, arms, args.allowance / 1000, cap=args.cap)
    drill = _since(t)
    t = _clock()
    text = d.to_html()
    page = _since(t)
    rows = sum(len(a.rows) for a in d.arms)
    traces = [s for a in d.arms for s in a.traces.values()]
    linked = sum(len(a.linked) for a in d.arms)
    print(f"{args.db}: {len(d.arms)} arms, {rows} episodes, {linked} linked, {len(traces)} traces")
    print(f"  load_arms {load[0]:.2f} s CPU ({load[1]:.2f} s wall); episode_drill {drill[0]:.2f} s CPU ({drill[1]:.2f} s wall); "
          f"to_html {page[0]:.2f} s CPU; {len(text) / 1e6:.2f} MB; a trace {sum(map(len, traces)) / max(len(traces), 1) / 1e3:.1f} kB mean")
    # The study-sized page, built for real from this database's rows and traces.
    share = linked / rows if rows else 0.0
    per_trace_cpu = drill[0] / max(len(traces), 1)
    big, n_traces = [], 0
    pool = traces or ["<svg></svg>"]
    for ae in d.arms:
        reps = -(-args.episodes // max(len(ae.rows), 1))
        new_rows = [dataclasses.replace(r, seed=r.seed + k * 100000) for k in range(reps) for r in ae.rows][:args.episodes]
        chosen = [r.seed for r in new_rows if r.linked][:args.cap]
        big.append(dataclasses.replace(ae, rows=new_rows, traced=chosen,
                                       traces={s: pool[(n_traces + i) % len(pool)] for i, s in enumerate(chosen)}))
        n_traces += len(chosen)
    t = _clock()
    big_text = EpisodeDrill(big, args.cap).to_html()
    big_page = _since(t)
    print(f"  at {args.episodes} episodes per arm: {sum(len(a.rows) for a in big)} rows, {n_traces} traces "
          f"(linked share {share:.2f}, cap {args.cap}): to_html {big_page[0]:.2f} s CPU, {len(big_text) / 1e6:.1f} MB; "
          f"traces drawn in about {per_trace_cpu * n_traces:.0f} s CPU ({per_trace_cpu * 1e3:.1f} ms each, measured above)")
    most = len(d.arms) * args.cap  # every arm at the cap: an upper bound on the traces' share of the page
    mean = sum(map(len, traces)) / max(len(traces), 1)
    print(f"  at most ({most} traces, every arm at the cap): about {(len(big_text) + (most - n_traces) * mean) / 1e6:.1f} MB, "
          f"traces drawn in about {per_trace_cpu * most:.0f} s CPU")


if __name__ == "__main__":
    main()
