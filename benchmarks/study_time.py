"""Projected wall time of the paper's whole study on this machine, from a short timing sample.

    python benchmarks/study_time.py [--episodes 192] [--workers 2] [--samples K]

Plans ``twoterm study paper`` (every table and figure of the Experiments
section, 192 matched episodes per arm), times one seed task of every group
of arms that shares a trunk (or of the ``--samples`` largest) with prefix
sharing and the default backend, and projects the whole study (target: under
one hour on 2 cores). The same estimate is what ``twoterm study paper
--dry-run`` prints.
"""

from __future__ import annotations

import argparse

from twoterm_cli.running.experiments import Settings, estimate, load_protocol, plan_study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=None, help="override every experiment's count (default: the protocol's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--samples", type=int, default=None, help="time only the K largest trunk groups (default: all)")
    args = ap.parse_args()
    plan = plan_study(load_protocol("paper"), Settings(workcells=("frontier_bench",), workers=args.workers), args.episodes)
    est = estimate(plan, samples=args.samples)
    print(f"paper protocol: {len(plan.plans)} experiments, {len(plan.arms)} distinct arms, {plan.episodes} arm-episodes")
    print(f"sample: {est.sample_arm_episodes} arm-episodes in {est.sample_seconds:.1f} s "
          f"= {est.per_arm_episode_s * 1000:.0f} ms per arm-episode (shared trunks, one process)")
    print(f"projected wall time with {args.workers} workers: {est.seconds / 60:.1f} min (target < 60 min)")


if __name__ == "__main__":
    main()
