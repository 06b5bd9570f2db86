"""Insert throughput of the results store on SQLite and PostgreSQL, and storing as a fraction of simulating.

Stores the same synthetic episodes (192 x 300 steps by default, one module: two
per-terminal clearance rows per step) into a fresh SQLite file and into a fresh
PostgreSQL database, and prints rows/s side by side with the time to store
one episode against simulating it (15 ms per control step, the robosuite rate
measured on these machines, unless --step-ms says otherwise). The PostgreSQL
database is --pg URL (an empty database you own; its tables are created) or,
by default, a throwaway local server started as the tests start theirs
(tests/_postgres.py: fsync off, so an upper bound for a durable server).

    python benchmarks/store_rate.py [--episodes 192] [--steps 300] [--modules 1] [--step-ms 15] [--pg URL | --no-pg]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _synthetic import synthetic_record  # noqa: E402

from twoterm_cli.arms import ArmConfig  # noqa: E402
from twoterm_cli.store import open_store  # noqa: E402


def _rate(db: str, recs) -> float:
    store = open_store(db)
    run = store.start_run("bench", [])
    arm = store.arm_id(ArmConfig(workcell="bench", policy="synthetic"))
    t0 = time.perf_counter()
    for r in recs:
        store.record(run, arm, r)
    dt = time.perf_counter() - t0
    store.engine.dispose()
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=192)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--modules", type=int, default=1)
    ap.add_argument("--step-ms", type=float, default=15.0)
    ap.add_argument("--pg", metavar="URL", help="an empty PostgreSQL database (default: a throwaway local server)")
    ap.add_argument("--no-pg", action="store_true", help="SQLite only")
    args = ap.parse_args()
    recs = [synthetic_record(s, steps=args.steps, modules=args.modules) for s in range(args.episodes)]
    rows = args.episodes * (1 + args.steps * (1 + 2 * args.modules))
    sim = args.steps * args.step_ms / 1000.0
    times = {}
    with tempfile.TemporaryDirectory() as d:
        times["sqlite"] = _rate(str(Path(d) / "bench.db"), recs)
    server = None
    if not args.no_pg:
        url = args.pg
        if url is None:
            from _postgres import PostgresServer

            server = PostgresServer()
            url = server.new_database("bench")
        try:
            times["postgresql"] = _rate(url, recs)
        finally:
            if server is not None:
                server.stop()
    print(f"episodes {args.episodes} x {args.steps} steps x {args.modules} module(s): {rows} rows each")
    print(f"{'store':<11} {'seconds':>8} {'rows/s':>10} {'ms/episode':>11} {'storing/simulating':>19}")
    for name, dt in times.items():
        per_ep = dt / args.episodes
        print(f"{name:<11} {dt:>8.2f} {rows / dt:>10,.0f} {per_ep * 1000:>11.1f} {100 * per_ep / sim:>18.2f}%")
    print(f"(simulating one episode: {sim:.1f} s at {args.step_ms:g} ms per step; target: storing < 5%)")
    if server is not None:
        print("(postgresql: a local throwaway server, fsync off, over TCP on 127.0.0.1)")


if __name__ == "__main__":
    main()
