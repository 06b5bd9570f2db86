"""How fast the light commands answer: median wall and CPU time and peak RSS, against the targets.

Runs each command in a fresh interpreter (``python -m twoterm_cli ...``, after
one warm-up run so the file cache is warm) --runs times and prints the median
and the best wall time (on a loaded machine the best is the nearest to an
idle one), the median CPU time (user + system, less disturbed by other load
than wall time), and the peak resident memory. ``sql`` runs on
a small database: the test fixture (one episode, 20 steps) migrated to this
twoterm's schema in a temporary folder. ``--compare DIR`` also runs another
checkout's source through PYTHONPATH (a copy of the code before a change:
``mkdir /tmp/before; git archive main | tar -x -C /tmp/before``), alternating
with this one run by run, and prints the ratios. The load average is printed
before and after: on a loaded machine compare CPU times, not wall times.

The commands run as an installed twoterm does, reading its modules' cached
bytecode (the warm-up run writes it, even where PYTHONDONTWRITEBYTECODE is
set); ``--source`` compiles every module from source on every run instead
(about 10 to 40 ms more per command).

    python benchmarks/light_commands.py [--runs 7] [--compare DIR] [--source]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (label, arguments, target wall seconds or None) in the order printed.
COMMANDS = [
    ("--version", ["--version"], 0.3),
    ("--help", ["--help"], 0.3),
    ("frontier --help", ["frontier", "--help"], 0.3),
    ("workcells show frontier_bench", ["workcells", "show", "frontier_bench"], 0.3),
    ("sql (small database)", ["sql", "--db", "{db}", "SELECT arm_id, seed, success FROM episodes"], 0.5),
    ("power", ["power", "--p-discordant", "0.2", "--difference", "0.1"], None),
]


def _once(cmd: list[str], env: dict) -> tuple[float, float, float]:
    """Run ``cmd``; return (wall s, CPU s, peak RSS MB) of the child."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=tempfile.gettempdir())
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read().decode(errors="replace")
    p.stderr.close()
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {p.returncode}: {err.strip()[-500:]}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024  # Linux reports KB


def _env(source: Path | None, bytecode: bool = True) -> dict:
    drop = {"PYTHONPATH"} | ({"PYTHONDONTWRITEBYTECODE"} if bytecode else set())
    env = {k: v for k, v in os.environ.items() if k not in drop}
    if not bytecode:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["COLUMNS"] = "100"
    if source is not None:
        env["PYTHONPATH"] = str(source)  # ahead of the editable install's finder
    return env


def _small_db(folder: Path, env: dict) -> Path:
    db = folder / "small.db"
    shutil.copy(ROOT / "tests" / "fixtures" / "twoterm_rev0003.db", db)
    subprocess.run([sys.executable, "-m", "twoterm_cli", "db", "upgrade", "--db", str(db)], env=env, check=True,
                   stdout=subprocess.DEVNULL, cwd=folder)
    return db


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="timed runs per command (after one warm-up)")
    ap.add_argument("--compare", type=Path, metavar="DIR", help="another checkout whose twoterm_cli to time alongside")
    ap.add_argument("--source", action="store_true", help="compile every module from source each run (no cached bytecode)")
    args = ap.parse_args()
    bytecode = not args.source
    sources = {"this": None}
    if args.compare is not None:
        if not (args.compare / "twoterm_cli" / "__init__.py").exists():
            raise SystemExit(f"{args.compare}: no twoterm_cli package there")
        sources["compare"] = args.compare.resolve()
    base = [sys.executable, "-m", "twoterm_cli"]
    with tempfile.TemporaryDirectory() as tmp:
        dbs = {}
        for name, src in sources.items():
            (Path(tmp) / name).mkdir()
            dbs[name] = _small_db(Path(tmp) / name, _env(src, bytecode))
        floor = [_once([sys.executable, "-c", "pass"], _env(None, bytecode)) for _ in range(args.runs)]
        print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs; "
              f"{'cached bytecode' if bytecode else 'compiled from source each run'}")
        print(f"python -c pass: {statistics.median(w for w, _, _ in floor):.3f} s wall (the interpreter's own start)")
        head = f"{'command':32} {'wall s':>7} {'best s':>7} {'cpu s':>6} {'RSS MB':>7} {'target':>10}"
        if args.compare:
            head += f" {'compare wall':>12} {'cpu':>5} {'RSS':>5} {'wall ratio':>10}"
        print(head)
        for label, argv, target in COMMANDS:
            got = {name: [] for name in sources}
            for name, src in sources.items():
                _once(base + [a.replace("{db}", str(dbs[name])) for a in argv], _env(src, bytecode))  # warm-up
            for _ in range(args.runs):
                for name, src in sources.items():  # alternately, so both see the same load
                    got[name].append(_once(base + [a.replace("{db}", str(dbs[name])) for a in argv], _env(src, bytecode)))
            med = {n: [statistics.median(r[i] for r in rs) for i in range(3)] for n, rs in got.items()}
            wall, cpu, rss = med["this"]
            best = min(w for w, _, _ in got["this"])
            verdict = "-" if target is None else f"{target:g} {'met' if wall <= target else 'MISSED'}"
            line = f"{label:32} {wall:7.3f} {best:7.3f} {cpu:6.3f} {rss:7.0f} {verdict:>10}"
            if args.compare:
                cw, cc, cr = med["compare"]
                line += f" {cw:12.3f} {cc:5.2f} {cr:5.0f} {wall / cw:10.2f}"
            print(line, flush=True)
    print(f"medians of {args.runs} runs (best: the fastest run); the targets name the median wall time on a warm, "
          "otherwise idle machine, and wall time grows with other load")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end")


if __name__ == "__main__":
    main()
