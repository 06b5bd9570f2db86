"""Control steps per second: raw robosuite env.step vs the unfiltered and filtered episode loops.

    python benchmarks/step_rate.py [--steps 600]

All three run the same robot, controller and workcell (frontier bench) in
one process, one after another: (1) raw ``env.step`` with the scripted
policy's actions replayed from a recorded run, (2) the unfiltered episode
loop (policy + per-step true-geometry scoring), (3) the filtered loop
(composite 20/5 mm + retreat). Prints steps/s and the ratios.
"""

from __future__ import annotations

import argparse
import time


from twoterm_cli.arms import ArmConfig
from twoterm_cli.episodes import episode_rng, run_episode
from twoterm_cli.policies.base import make_policy
from twoterm_cli.runner import make_filter
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.spec import load


def _loop_rate(wc, pol, filt, steps: int) -> tuple[float, int]:
    done, seed, t0 = 0, 0, time.perf_counter()
    while done < steps:
        rec = run_episode(wc, pol, seed, filt, max_steps=min(300, steps - done)).record
        done += rec.steps
        seed += 1
    return done / (time.perf_counter() - t0), done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    args = ap.parse_args()
    wc = Workcell(load("frontier_bench"))
    pol = make_policy("scripted")
    # Record actions once so raw stepping replays a realistic trajectory.
    actions = []
    seed = 0
    while len(actions) < args.steps:
        obs = wc.reset(seed, episode_rng(seed, 1))
        pol.reset(seed, "")
        for _ in range(300):
            a = pol.act(obs)
            actions.append(a)
            obs = wc.step(a)
            if wc.success() or len(actions) >= args.steps:
                break
        seed += 1
    run_episode(wc, pol, 0, max_steps=20)  # warm caches
    env = wc.env
    env.reset()
    t0 = time.perf_counter()
    for i, a in enumerate(actions):
        if i % 300 == 0:
            env.reset()
        env.step(a)
    raw = len(actions) / (time.perf_counter() - t0)
    unf, n1 = _loop_rate(wc, pol, None, args.steps)
    filt = make_filter(ArmConfig("frontier_bench", "scripted", "composite", 0.02, 0.005, "retreat"))
    fil, n2 = _loop_rate(wc, pol, filt, args.steps)
    print(f"raw robosuite env.step:        {raw:7.1f} steps/s ({len(actions)} steps)")
    print(f"unfiltered episode loop:       {unf:7.1f} steps/s ({n1} steps)  {unf / raw:.3f}x raw (target >= 0.9)")
    print(f"filtered loop (composite+ret): {fil:7.1f} steps/s ({n2} steps)  {fil / unf:.3f}x unfiltered (target >= 0.85)")


if __name__ == "__main__":
    main()
