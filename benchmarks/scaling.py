"""Episodes per second with 1 and 2 worker processes, and memory per worker.

    python benchmarks/scaling.py [--episodes 24] [--workcell frontier_bench]

Runs the same unfiltered episodes (seeds 0..N-1) through the experiment
executor with 1 worker, then with 2, each into its own temporary database
(the parent is the single writer), and prints episodes/s, their ratio and
the peak resident memory of a worker.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from twoterm_cli.experiments import Settings, reach, run_plan
from twoterm_cli.store import open_store


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=24)
    ap.add_argument("--workcell", default="frontier_bench")
    args = ap.parse_args()
    rates = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            store = open_store(Path(d) / "s.db")
            plan = reach(Settings(workcells=(args.workcell,), episodes=args.episodes, workers=workers))
            t0 = time.perf_counter()
            res = run_plan(store, plan)
            dt = time.perf_counter() - t0
            rates[workers] = res.added / dt
            print(f"{workers} worker(s): {res.added} episodes in {dt:.1f} s = {rates[workers]:.2f} episodes/s")
    print(f"ratio 2/1: {rates[2] / rates[1]:.2f} (target >= 1.8 on 2 cores)")
    kid = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: worker {kid:.0f} MB; parent (1-worker run simulates in-process) {me:.0f} MB")


if __name__ == "__main__":
    main()
