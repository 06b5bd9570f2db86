"""Insert throughput of the results store, and storing as a fraction of simulating.

Stores 192 synthetic episodes x 300 steps (one module: two per-terminal
clearance rows per step) into a fresh SQLite file and prints rows/s and the
time to store one episode against simulating it (15 ms per control step, the
robosuite rate measured on these machines, unless --step-ms says otherwise).

    python benchmarks/store_rate.py [--episodes 192] [--steps 300] [--modules 1] [--step-ms 15]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=192)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--modules", type=int, default=1)
    ap.add_argument("--step-ms", type=float, default=15.0)
    args = ap.parse_args()
    recs = [synthetic_record(s, steps=args.steps, modules=args.modules) for s in range(args.episodes)]
    with tempfile.TemporaryDirectory() as d:
        store = open_store(Path(d) / "bench.db")
        run = store.start_run("bench", [])
        arm = store.arm_id(ArmConfig(workcell="bench", policy="synthetic"))
        t0 = time.perf_counter()
        for r in recs:
            store.record(run, arm, r)
        dt = time.perf_counter() - t0
        size = (Path(d) / "bench.db").stat().st_size + sum(p.stat().st_size for p in Path(d).glob("bench.db-*"))
    rows = args.episodes * (1 + args.steps * (1 + 2 * args.modules))
    per_ep = dt / args.episodes
    sim = args.steps * args.step_ms / 1000.0
    print(f"episodes {args.episodes} x {args.steps} steps x {args.modules} module(s): {rows} rows in {dt:.2f} s")
    print(f"insert rate: {rows / dt:,.0f} rows/s; {per_ep * 1000:.1f} ms per episode; database {size / 1e6:.1f} MB")
    print(f"storing / simulating one episode: {per_ep:.3f} s / {sim:.1f} s = {100 * per_ep / sim:.2f}% (target < 5%)")


if __name__ == "__main__":
    main()
