"""The behaviour-cloning policy: training wall time, unfiltered success and hazard, inference cost.

    python benchmarks/bc.py [--demos 200] [--episodes 192] [--workers 2] [--out bc.npz] [--skip-train]
                            [--baseline]

1. Trains ``twoterm policy train --workcell frontier_bench --demos N --workers W``
   (demos and training together; target <= 10 min on 2 cores; wall and CPU
   seconds, since the 2 cores may be shared), unless ``--skip-train`` reuses
   the checkpoint at ``--out``; says whether it is byte for byte the shipped one.
2. Runs ``twoterm reach --policy bc:OUT`` unfiltered on frontier_bench for
   ``--episodes`` (evaluation seeds 0.., disjoint from the demo seeds) and
   reads success and the 20 mm hazard rate from the store (targets: success
   >= 0.5, hazard in [0.05, 0.45]); ``--baseline`` runs the scripted policy
   on the same seeds for comparison.
3. Times ``BCPolicy.act`` on observations of one real episode (microseconds
   per step, median of repeated passes), beside the lean control step.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TWOTERM = [sys.executable, "-m", "twoterm_cli"]


def _run(args: list[str]) -> tuple[float, float]:
    """Run a twoterm command; return (wall seconds, CPU seconds of it and its workers)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([*TWOTERM, *args], check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _rates(db: str, policy: str, allowance_m: float = 0.020) -> dict:
    from sqlalchemy import create_engine, text

    eng = create_engine(f"sqlite:///{db}")
    with eng.connect() as c:
        rows = c.execute(text(
            "SELECT e.success, e.tightest_clearance_m, e.steps FROM episodes e JOIN arms a ON a.id = e.arm_id "
            "WHERE a.policy = :p AND a.predicate = 'none' AND e.status = 'ok'"), {"p": policy}).all()
    n = len(rows)
    succ = sum(bool(r[0]) for r in rows)
    haz = sum(r[1] is not None and r[1] <= allowance_m for r in rows)
    return {"episodes": n, "success": succ / n, "hazard_20mm": haz / n, "mean_steps": float(np.mean([r[2] for r in rows]))}


def _inference_us(path: str) -> dict:
    from twoterm_cli.policies.bc import BCPolicy
    from twoterm_cli.seeds import LAYOUT_STREAM, episode_rng
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.spec import load

    pol = BCPolicy.load(path)
    wc = Workcell(load("frontier_bench"), backend="lean")
    obs = wc.reset(7, episode_rng(7, LAYOUT_STREAM))
    pol.reset(7, "")
    seen, step_s = [], []
    for _ in range(200):
        seen.append(obs)
        a = pol.act(obs)
        t0 = time.perf_counter()
        obs = wc.step(a)
        step_s.append(time.perf_counter() - t0)
        if wc.success():
            break
    wc.close()
    passes = []
    for _ in range(20):
        t0 = time.perf_counter()
        for o in seen:
            pol.act(o)
        passes.append((time.perf_counter() - t0) / len(seen))
    return {"act_us": 1e6 * float(np.median(passes)), "lean_step_us": 1e6 * float(np.median(step_s))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=200)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--episodes", type=int, default=192)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="checkpoint path (default: a temporary folder)")
    ap.add_argument("--skip-train", action="store_true", help="evaluate the checkpoint at --out as it is")
    ap.add_argument("--baseline", action="store_true", help="also run the scripted policy on the same seeds")
    ap.add_argument("--db", default=None, help="results database (default: a temporary file)")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="twoterm-bc-")
    out = args.out or os.path.join(tmp, "bc.npz")
    db = args.db or os.path.join(tmp, "bc.db")
    result: dict = {"demos": args.demos, "workers": args.workers, "cores": os.cpu_count()}
    if not args.skip_train:
        result["train_wall_s"], result["train_cpu_s"] = _run(["policy", "train", "--workcell", "frontier_bench", "--demos", str(args.demos),
                                       "--epochs", str(args.epochs), "--workers", str(args.workers), "--out", out, "-q"])
    policy = f"bc:{out}"
    common = ["--workcell", "frontier_bench", "--episodes", str(args.episodes), "--workers", str(args.workers),
              "--db", db, "-q"]
    result["eval_wall_s"], result["eval_cpu_s"] = _run(["reach", "--policy", policy, *common])
    result["bc"] = _rates(db, policy)
    if args.baseline:
        _run(["reach", "--policy", "scripted", *common])
        result["scripted"] = _rates(db, "scripted")
    result.update(_inference_us(out))
    with np.load(out) as z:
        meta = json.loads(str(z["meta"]))
    result["demos_kept"] = meta["demos_kept"]
    from twoterm_cli.policies.bc import load_checkpoint, shipped_checkpoint

    result["content_hash"] = load_checkpoint(out).digest
    result["equals_shipped_checkpoint"] = result["content_hash"] == load_checkpoint(shipped_checkpoint()).digest
    result["checkpoint_bytes"] = Path(out).stat().st_size
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
