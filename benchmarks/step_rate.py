"""Control steps per second: raw robosuite env.step vs the lean stepper, and the unfiltered and filtered episode loops.

    python benchmarks/step_rate.py [--steps 600] [--rounds 3] [--workcell frontier_bench] [--raw-only]

All run the same robot, controller and workcell (``--workcell``, default the
frontier bench; a LIBERO workcell such as ``libero_frontier_bench`` times
LIBERO's own ``env.step``, target lean >= 4x) in one process: (1) raw
``env.step`` and (2) the lean stepper (``LeanStepper.step``, backend
"lean"), both replaying the scripted policy's actions recorded in one
run, timed alternately episode by episode (``--rounds`` passes over the
actions) so that load from other processes falls on both alike; (3) the
unfiltered episode loop (policy + per-step true-geometry scoring) and (4) the
filtered loop (composite 20/5 mm + retreat), each on both backends. Prints
steps/s and the ratios.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from twoterm_cli.arms import ArmConfig
from twoterm_cli.rollout.episodes import episode_rng, run_episode
from twoterm_cli.policies.registry import make_policy
from twoterm_cli.running.build import make_filter
from twoterm_cli.workcells.env import Workcell
from twoterm_cli.workcells.lean import LeanStepper
from twoterm_cli.workcells.spec import load


def _loop_rate(wc, pol, filt, steps: int) -> tuple[float, int]:
    done, seed, t0 = 0, 0, time.perf_counter()
    while done < steps:
        rec = run_episode(wc, pol, seed, filt, max_steps=min(300, steps - done)).record
        done += rec.steps
        seed += 1
    return done / (time.perf_counter() - t0), done


def _raw_rates(wc, episodes: list[tuple[int, list]], rounds: int) -> dict[str, tuple[float, float]]:
    """Return {backend: (wall, cpu) control steps/s}, timing robosuite and lean alternately, one episode at a time.

    CPU time (this process's, ``time.process_time``) is less disturbed than
    wall time when other processes share the cores.
    """
    env = wc.env
    wall = {"robosuite": 0.0, "lean": 0.0}
    cpu = dict(wall)
    n = 0
    for _ in range(rounds):
        for seed, actions in episodes:
            for backend in wall:
                wc.reset(seed, episode_rng(seed, 1))
                step = LeanStepper(env).step if backend == "lean" else env.step
                t0, c0 = time.perf_counter(), time.process_time()
                for a in actions:
                    step(a)
                wall[backend] += time.perf_counter() - t0
                cpu[backend] += time.process_time() - c0
            n += len(actions)
    return {b: (n / wall[b], n / cpu[b]) for b in wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workcell", default="frontier_bench")
    ap.add_argument("--raw-only", action="store_true", help="time raw env.step and lean steps only, not the episode loops")
    args = ap.parse_args()
    spec = load(args.workcell)
    # LIBERO's env.step also updates the observables of every object in its scene, more
    # bookkeeping than the home-built scenes carry: the target there is 4x.
    target = 4.0 if getattr(spec, "libero", None) is not None else 2.5
    wc = Workcell(spec)
    pol = make_policy("scripted")
    # Record actions once so raw stepping replays a realistic trajectory.
    episodes, total, seed = [], 0, 0
    while total < args.steps:
        obs = wc.reset(seed, episode_rng(seed, 1))
        pol.reset(seed, "")
        actions = []
        for _ in range(300):
            a = pol.act(obs)
            actions.append(a)
            obs = wc.step(a)
            if wc.success() or total + len(actions) >= args.steps:
                break
        episodes.append((seed, actions))
        total += len(actions)
        seed += 1
    run_episode(wc, pol, 0, max_steps=20)  # warm caches
    wc.reset(0, episode_rng(0, 1))
    LeanStepper(wc.env).step(np.zeros(7))  # compile (or load) the lean kernels
    rates = _raw_rates(wc, episodes, args.rounds)
    (raw, raw_cpu), (lean, lean_cpu) = rates["robosuite"], rates["lean"]
    print(f"workcell {args.workcell}: {type(wc.env).__name__}")
    print(f"raw robosuite env.step:        {raw:7.1f} steps/s ({total * args.rounds} steps, alternating with lean); "
          f"{raw_cpu:.1f} per CPU second")
    print(f"raw lean step:                 {lean:7.1f} steps/s ({total * args.rounds} steps)  {lean / raw:.2f}x robosuite "
          f"(target >= {target:g}); {lean_cpu:.1f} per CPU second, {lean_cpu / raw_cpu:.2f}x")
    if args.raw_only:
        return
    unf, n1 = _loop_rate(wc, pol, None, args.steps)
    filt = make_filter(ArmConfig(args.workcell, "scripted", "composite", 0.02, 0.005, "retreat"))
    fil, n2 = _loop_rate(wc, pol, filt, args.steps)
    wl = Workcell(spec, backend="lean")
    unf_l, n3 = _loop_rate(wl, pol, None, args.steps)
    fil_l, n4 = _loop_rate(wl, pol, filt, args.steps)
    print(f"unfiltered episode loop:       {unf:7.1f} steps/s ({n1} steps)  {unf / raw:.3f}x raw (target >= 0.9)")
    print(f"filtered loop (composite+ret): {fil:7.1f} steps/s ({n2} steps)  {fil / unf:.3f}x unfiltered (target >= 0.85)")
    print(f"lean unfiltered loop:          {unf_l:7.1f} steps/s ({n3} steps)  {unf_l / unf:.2f}x robosuite loop")
    print(f"lean filtered loop:            {fil_l:7.1f} steps/s ({n4} steps)  {fil_l / fil:.2f}x robosuite loop")


if __name__ == "__main__":
    main()
