"""Episodes per second with 1 and 2 local worker processes and 2 Ray actors, the Ray overhead per episode.

    python benchmarks/scaling.py [--episodes 24] [--workcell frontier_bench] [--max-steps N] [--no-ray]

Runs the same unfiltered episodes (seeds 0..N-1) through the experiment
executor with 1 local worker, 2 local workers and 2 Ray actors (a local Ray
with 2 CPUs), each into its own temporary database (the parent is the single
writer), and prints episodes/s, the 2/1 ratio, peak resident memory of a
worker, and Ray's overhead per episode against the local pool of the same
size. Ray's own start (a fixed cost per command) is timed apart; the actors'
start and simulator construction count in the run, as the local workers' do.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from twoterm_cli.running.experiments import Settings, reach, run_plan
from twoterm_cli.store import open_store


def _fresh_import_s(n: int) -> float:
    """Return the wall time of n fresh Ray actors importing what an episode needs, in parallel."""
    import ray

    @ray.remote(num_cpus=1)
    class Importer:
        def load(self) -> bool:
            import robosuite  # noqa: F401

            from twoterm_cli.workcells import env  # noqa: F401
            return True

    t0 = time.perf_counter()
    actors = [Importer.remote() for _ in range(n)]
    ray.get([a.load.remote() for a in actors])
    dt = time.perf_counter() - t0
    for a in actors:
        ray.kill(a)
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=24)
    ap.add_argument("--workcell", default="frontier_bench")
    ap.add_argument("--max-steps", type=int, default=None, help="cap on control steps (a shorter run)")
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()
    rates, times = {}, {}
    cases = [("local", 1), ("local", 2)] + ([] if args.no_ray else [("ray", 2)])
    for executor, workers in cases:
        if executor == "ray":
            import ray

            t0 = time.perf_counter()
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
            print(f"Ray start (local, {workers} CPUs): {time.perf_counter() - t0:.1f} s (not counted below)")
        with tempfile.TemporaryDirectory() as d:
            store = open_store(Path(d) / "s.db")
            plan = reach(Settings(workcells=(args.workcell,), episodes=args.episodes, workers=workers, max_steps=args.max_steps,
                                  executor=executor))
            t0 = time.perf_counter()
            res = run_plan(store, plan)
            dt = time.perf_counter() - t0
            key = (executor, workers)
            rates[key], times[key] = res.added / dt, dt
            print(f"{executor} {workers} worker(s): {res.added} episodes in {dt:.1f} s = {rates[key]:.2f} episodes/s")
    print(f"ratio local 2/1: {rates[('local', 2)] / rates[('local', 1)]:.2f} (target >= 1.8 on 2 cores)")
    if ("ray", 2) in rates:
        over = (times[("ray", 2)] - times[("local", 2)]) / args.episodes * 1000
        print(f"ratio ray 2 / local 2: {rates[('ray', 2)] / rates[('local', 2)]:.2f}; Ray overhead {over:.0f} ms per episode")
        # Most of it is fixed: an actor is a fresh process that imports robosuite
        # and twoterm, where the local pool forks a parent that has them loaded.
        warm = _fresh_import_s(2)
        fixed = warm / args.episodes * 1000
        print(f"  of which fixed: a fresh Ray worker imports robosuite and twoterm in {warm:.1f} s"
              f" ({fixed:.0f} ms per episode over {args.episodes}); the rest, {over - fixed:.0f} ms per episode,"
              " is scheduling and moving records")
    kid = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: local worker {kid:.0f} MB; parent (1-worker run simulates in-process) {me:.0f} MB")


if __name__ == "__main__":
    main()
