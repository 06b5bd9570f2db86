"""Time and peak memory of the reading commands on a large results database.

Synthesizes a database through the store's own writer (Store.record, as the
experiment commands store episodes): ARMS arms of a frontier (the unfiltered
arm and conjunctive margins) x EPISODES seeds x STEPS steps, one module. Then
runs `twoterm report --out`, `twoterm db info`, `twoterm export` (CSV) and `twoterm sql "SELECT * FROM
steps"` (CSV to /dev/null) on it, each as its own process under GNU time, and
prints the wall time and the peak resident memory of each. Run it at two
sizes to see what grows with the number of step rows:

    python benchmarks/resources.py --episodes 200 --steps 300
    python benchmarks/resources.py --episodes 800 --steps 300

The paper's full study is about 30,000 episodes of up to 300 steps (several
GB of SQLite); --episodes and --steps reach it where the disk and time allow.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _synthetic import synthetic_record  # noqa: E402

from twoterm_cli.arms import ArmConfig  # noqa: E402
from twoterm_cli.store import open_store  # noqa: E402


def build(db: Path, arms: int, episodes: int, steps: int) -> float:
    """Write the synthetic database; return the seconds it took."""
    t0 = time.perf_counter()
    store = open_store(db)
    run = store.start_run("resources-benchmark", [])
    configs = [ArmConfig(workcell="frontier_bench", policy="scripted")] + [
        ArmConfig(workcell="frontier_bench", policy="scripted", predicate="conjunctive", margin_m=0.005 * (i + 1), fallback="retreat")
        for i in range(arms - 1)]
    for k, cfg in enumerate(configs):
        a = store.arm_id(cfg)
        for seed in range(episodes):
            store.record(run, a, synthetic_record(seed, steps=steps, tightest=0.002 * ((seed * 7 + k) % 25),
                                                  success=(seed + k) % 5 != 0, interventions=(k * seed) % 7))
    store.finish_run(run)
    store.engine.dispose()
    return time.perf_counter() - t0


def measure(args: list[str], cwd: Path) -> tuple[float, int, int]:
    """Run ``twoterm ARGS`` under GNU time; return (wall seconds, peak RSS in MiB, exit status)."""
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "twoterm_cli", *args]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr)
    return wall, (int(m.group(1)) // 1024 if m else -1), r.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--arms", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--keep", type=Path, default=None, help="Write the database here (and keep it) instead of a temporary folder.")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        db = a.keep or tmp / "large.db"
        took = build(db, a.arms, a.episodes, a.steps)
        size = os.path.getsize(db) / 2**20
        print(f"database: {a.arms} arms x {a.episodes} episodes x {a.steps} steps = {a.arms * a.episodes * a.steps:,} step rows, "
              f"{size:.0f} MiB, written in {took:.1f} s")
        baseline = measure(["--version"], tmp)
        print(f"{'twoterm --version':<28} {baseline[0]:7.2f} s  {baseline[1]:6d} MiB  (start-up alone)")
        for label, args in (("report --out", ["report", "--db", str(db), "--out", str(tmp / "rep")]),
                            ("db info", ["db", "info", "--db", str(db)]),
                            ("export --format csv", ["export", "--db", str(db), "--out", str(tmp / "episodes.csv")]),
                            ("sql SELECT * FROM steps", ["sql", "SELECT * FROM steps", "--db", str(db), "--format", "csv"])):
            wall, rss, rc = measure(args, tmp)
            print(f"{label:<28} {wall:7.2f} s  {rss:6d} MiB" + ("" if rc == 0 else f"  (exit {rc})"))


if __name__ == "__main__":
    main()
