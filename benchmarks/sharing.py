"""Counterfactual prefix sharing: a frontier's seeds run shared and from scratch, alternately; time and steps.

    python benchmarks/sharing.py [--episodes 64] [--workcell frontier_bench] [--backend lean]

The frontier of the paper's main comparison (conjunctive 5, 10, 20, 30 mm;
two-site 5, 10, 20 mm; composite 20 mm with floors 5 and 10 mm; retreat; plus
the unfiltered arm) on one process. Seed by seed it runs the seed's arms
once with sharing (one unfiltered trunk, each filtered arm branched at its
first rejection) and once from scratch, alternately, so load from other
processes falls on both alike, and checks the two give the same records.
Prints simulated and inherited steps, wall and CPU time per mode, and the
shared / from-scratch ratios (target: wall time <= 0.4).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from twoterm_cli.running.executor import SeedTask, WorkerState
from twoterm_cli.running.experiments import Settings, frontier

FIELDS = ("payload_pos", "true_clearance", "seen_clearance", "rejected", "slack", "contact", "cmd", "exec")


def frontier_arms(workcell: str, episodes: int, backend: str):
    s = Settings(workcells=(workcell,), episodes=episodes, workers=1, backend=backend)
    arms = {}
    for pred, margins, floors in (("conjunctive", [0.005, 0.010, 0.020, 0.030], [None]),
                                  ("two_site", [0.005, 0.010, 0.020], [None]),
                                  ("composite", [0.020], [0.005, 0.010])):
        for a in frontier(s, pred, margins, floors).arms:
            arms[a.config_hash] = a
    return list(arms.values())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--workcell", default="frontier_bench")
    ap.add_argument("--backend", default="lean")
    args = ap.parse_args()
    arms = frontier_arms(args.workcell, args.episodes, args.backend)
    state = WorkerState()
    state.run(SeedTask(10_000, tuple(a for a in arms if not a.filtered)))  # build the simulator outside the timing
    wall = {True: 0.0, False: 0.0}
    cpu = dict(wall)
    steps = {"stored": 0, "inherited": 0}
    mismatches = 0
    for seed in range(args.episodes):
        got = {}
        for share in (True, False) if seed % 2 == 0 else (False, True):
            t0, c0 = time.perf_counter(), time.process_time()
            got[share] = {a.config_hash: r.record for a, r in state.run(SeedTask(seed, tuple(arms), share=share))}
            wall[share] += time.perf_counter() - t0
            cpu[share] += time.process_time() - c0
        for h, rec in got[True].items():
            other = got[False][h]
            steps["stored"] += rec.steps
            steps["inherited"] += rec.inherited_steps
            same = rec.success == other.success and rec.steps == other.steps and all(
                np.array_equal(getattr(rec, f), getattr(other, f), equal_nan=getattr(rec, f).dtype.kind == "f")
                for f in FIELDS)
            mismatches += not same
    # CPU time counts this process only: a branch runs in a forked child, so for the shared mode
    # the wall time is the honest figure (the trunk waits for each child).
    simulated = steps["stored"] - steps["inherited"]
    print(f"{len(arms)} arms x {args.episodes} seeds on {args.workcell} ({args.backend} backend), one process")
    print(f"steps stored: {steps['stored']}, inherited from a shared trunk or branch: {steps['inherited']} "
          f"({100 * steps['inherited'] / steps['stored']:.0f}%), simulated: {simulated}")
    print(f"from scratch: {wall[False]:.1f} s wall, {cpu[False]:.1f} s CPU")
    print(f"shared:       {wall[True]:.1f} s wall")
    print(f"shared / from scratch, wall time: {wall[True] / wall[False]:.3f} (target <= 0.4)")
    print(f"records identical between the modes: {len(arms) * args.episodes - mismatches} of {len(arms) * args.episodes}")


if __name__ == "__main__":
    main()
