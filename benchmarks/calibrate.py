"""Unfiltered calibration of workcells: success rate, hazard rate and tightest clearances.

    python benchmarks/calibrate.py frontier_bench fixed_bench_72 --episodes 64 --workers 2

For each workcell it runs the workcell's default policy unfiltered on seeds
0..N-1 and prints success rate, the 20 mm hazard rate (with Wilson 95%
interval) and the distribution of the tightest simultaneous clearance.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from twoterm_cli.running.executor import LocalExecutor, SeedTask, default_workers
from twoterm_cli.running.experiments import Settings, reach
from twoterm_cli.results.stats import wilson


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workcells", nargs="+")
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--policy", default=None, help="default: the workcell's own")
    args = ap.parse_args()
    ex = LocalExecutor(args.workers)
    print(f"{'workcell':<26} {'policy':<13} {'n':>4} {'success':>8} {'hazard20':>9} {'95% CI':>14} {'hazard10':>9} "
          f"{'tightest mm: min':>17} {'p10':>7} {'p50':>7} {'errors':>6} {'s/ep':>5}", flush=True)
    for name in args.workcells:
        # The reach plan builds the unfiltered arm with its whole identity, as the commands do.
        (arm,) = reach(Settings(workcells=(name,), policy=args.policy, episodes=args.episodes, workers=args.workers)).arms
        policy, name = arm.policy, arm.workcell
        t0 = time.perf_counter()
        recs = [r.record for _, _, r in ex.run(SeedTask(s, (arm,)) for s in range(args.episodes))]
        dt = time.perf_counter() - t0
        ok = [r for r in recs if r.status == "ok"]
        tight = np.array([r.tightest_clearance_m for r in ok]) * 1000
        succ = np.mean([r.success for r in ok])
        haz = sum(r.hazard(0.020) for r in ok)
        haz10 = sum(r.hazard(0.010) for r in ok)
        lo, hi = wilson(haz, len(ok))
        print(f"{name:<26} {policy:<13} {len(ok):>4} {succ:>8.3f} {haz / len(ok):>9.3f} {f'[{lo:.3f}, {hi:.3f}]':>14} "
              f"{haz10 / len(ok):>9.3f} {tight.min():>17.1f} {np.percentile(tight, 10):>7.1f} {np.percentile(tight, 50):>7.1f} "
              f"{len(recs) - len(ok):>6} {dt / len(recs):>5.2f}", flush=True)


if __name__ == "__main__":
    main()
