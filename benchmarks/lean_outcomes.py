"""Episode outcomes on the robosuite and lean backends, seed by seed (frontier bench, unfiltered).

    python benchmarks/lean_outcomes.py [--seeds 32] [--workcell frontier_bench] [--policy scripted] [--no-reference]

Each seed runs the closed-loop policy once per backend through the ordinary
episode loop, unfiltered. Per seed it prints success, the 20 mm hazard flag,
the number of steps, the tightest clearance on each backend and how far the
payload's recorded paths drift apart (max over steps); then how many seeds
agree on both success and hazard (target: >= 31 of 32).

For scale, a third run per seed repeats robosuite with one joint of the
initial state moved by one unit in the last place (1 ulp, ~1e-16 rad): the
drift of that run from the first shows how far robosuite's own trajectory
moves under a rounding-sized change (contacts amplify it).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from twoterm_cli.rollout.episodes import run_episode
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load

ALLOWANCE_M = 0.020


def _drift_mm(a, b) -> float:
    """Return the largest distance between two records' payload positions over their common steps (mm)."""
    n = min(a.steps, b.steps)
    return float(np.abs(a.payload_pos[:n] - b.payload_pos[:n]).max()) * 1e3 if n else float("nan")


def _nudged_reset(wc):
    real = wc.reset

    def reset(seed, layout_rng):
        obs = real(seed, layout_rng)
        q = wc.sim.data._data.qpos
        q[1] = np.nextafter(q[1], np.inf)  # joint 2 of the Panda (non-zero at the start)
        return obs

    return reset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--workcell", default="frontier_bench")
    ap.add_argument("--policy", default="scripted")
    ap.add_argument("--no-reference", action="store_true", help="skip the robosuite 1-ulp reference run")
    args = ap.parse_args()
    spec = load(args.workcell)
    cells = {b: Workcell(spec, backend=b) for b in Workcell.BACKENDS}
    pol = make_policy(args.policy)
    wall = {b: 0.0 for b in cells}
    steps = {b: 0 for b in cells}
    agree = 0
    nudged = None
    if not args.no_reference:
        nudged = Workcell(spec)
        nudged.reset = _nudged_reset(nudged)
    print(f"{'seed':>4}  {'success rs/lean':>15}  {'hazard20 rs/lean':>16}  {'steps rs/lean':>13}  "
          f"{'tightest mm rs/lean':>19}  {'drift mm lean':>13}  {'rs 1-ulp':>9}  agree")
    for seed in range(args.seeds):
        recs = {}
        for b, wc in cells.items():
            t0 = time.perf_counter()
            recs[b] = run_episode(wc, pol, seed).record
            wall[b] += time.perf_counter() - t0
            steps[b] += recs[b].steps
        r, q = recs["robosuite"], recs["lean"]
        n = min(r.steps, q.steps)
        drift = _drift_mm(r, q)
        ref = _drift_mm(r, run_episode(nudged, pol, seed).record) if nudged is not None else float("nan")
        same = r.status == q.status and r.success == q.success and r.hazard(ALLOWANCE_M) == q.hazard(ALLOWANCE_M)
        agree += same
        tr = r.tightest_clearance_m * 1e3 if r.tightest_clearance_m is not None else float("nan")
        tq = q.tightest_clearance_m * 1e3 if q.tightest_clearance_m is not None else float("nan")
        print(f"{seed:>4}  {int(r.success):>7}/{int(q.success):<7}  {int(r.hazard(ALLOWANCE_M)):>8}/{int(q.hazard(ALLOWANCE_M)):<7}  "
              f"{r.steps:>6}/{q.steps:<6}  {tr:>9.3f}/{tq:<9.3f}  {drift:>13.2e}  {ref:>9.2e}  {'yes' if same else 'NO'}", flush=True)
    print(f"agree on success and hazard ({ALLOWANCE_M * 1e3:.0f} mm): {agree} of {args.seeds} (target >= {args.seeds - 1})")
    for b in cells:
        print(f"{b:>9}: {steps[b]} steps in {wall[b]:.1f} s = {steps[b] / wall[b]:.1f} episode-loop steps/s")
    print(f"lean / robosuite episode-loop rate: {(steps['lean'] / wall['lean']) / (steps['robosuite'] / wall['robosuite']):.2f}x")
    for wc in [*cells.values(), *([nudged] if nudged is not None else [])]:
        wc.close()


if __name__ == "__main__":
    main()
