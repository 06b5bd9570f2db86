"""Episode outcomes on the robosuite and lean backends, seed by seed (frontier bench, unfiltered).

    python benchmarks/lean_outcomes.py [--seeds 32] [--workcell frontier_bench] [--policy scripted]

Each seed runs the closed-loop policy once per backend through the ordinary
episode loop, unfiltered. Per seed it prints success, the 20 mm hazard flag,
the number of steps, the tightest clearance on each backend and how far the
payload's recorded paths drift apart; then how many seeds agree on both
success and hazard (target: >= 31 of 32).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from twoterm_cli.episodes import run_episode
from twoterm_cli.policies.base import make_policy
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load

ALLOWANCE_M = 0.020


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--workcell", default="frontier_bench")
    ap.add_argument("--policy", default="scripted")
    args = ap.parse_args()
    spec = load(args.workcell)
    cells = {b: Workcell(spec, backend=b) for b in Workcell.BACKENDS}
    pol = make_policy(args.policy)
    wall = {b: 0.0 for b in cells}
    steps = {b: 0 for b in cells}
    agree = 0
    print(f"{'seed':>4}  {'success rs/lean':>15}  {'hazard20 rs/lean':>16}  {'steps rs/lean':>13}  "
          f"{'tightest mm rs/lean':>19}  {'path drift mm':>13}  agree")
    for seed in range(args.seeds):
        recs = {}
        for b, wc in cells.items():
            t0 = time.perf_counter()
            recs[b] = run_episode(wc, pol, seed).record
            wall[b] += time.perf_counter() - t0
            steps[b] += recs[b].steps
        r, q = recs["robosuite"], recs["lean"]
        n = min(r.steps, q.steps)
        drift = float(np.abs(r.payload_pos[:n] - q.payload_pos[:n]).max()) * 1e3 if n else float("nan")
        same = r.status == q.status and r.success == q.success and r.hazard(ALLOWANCE_M) == q.hazard(ALLOWANCE_M)
        agree += same
        tr = r.tightest_clearance_m * 1e3 if r.tightest_clearance_m is not None else float("nan")
        tq = q.tightest_clearance_m * 1e3 if q.tightest_clearance_m is not None else float("nan")
        print(f"{seed:>4}  {int(r.success):>7}/{int(q.success):<7}  {int(r.hazard(ALLOWANCE_M)):>8}/{int(q.hazard(ALLOWANCE_M)):<7}  "
              f"{r.steps:>6}/{q.steps:<6}  {tr:>9.3f}/{tq:<9.3f}  {drift:>13.2e}  {'yes' if same else 'NO'}", flush=True)
    print(f"agree on success and hazard ({ALLOWANCE_M * 1e3:.0f} mm): {agree} of {args.seeds} (target >= {args.seeds - 1})")
    for b in cells:
        print(f"{b:>9}: {steps[b]} steps in {wall[b]:.1f} s = {steps[b] / wall[b]:.1f} episode-loop steps/s")
    print(f"lean / robosuite episode-loop rate: {(steps['lean'] / wall['lean']) / (steps['robosuite'] / wall['robosuite']):.2f}x")
    for wc in cells.values():
        wc.close()


if __name__ == "__main__":
    main()
