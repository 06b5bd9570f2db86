"""How fast the light commands answer: median wall and CPU time and peak RSS, against the targets.

Runs each command in a fresh interpreter (``python -m twoterm_cli ...``, after
one warm-up run so the file cache is warm) --runs times, round by round
(every command once per round, so the host's own changes in speed fall on
all of them alike), and prints the median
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

``--installed`` times each checkout installed as the README installs it
(``pip install .``): a development environment's editable install adds its
finder to every interpreter start.

    python benchmarks/light_commands.py [--runs 7] [--compare DIR] [--source] [--installed]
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


def _small_db(folder: Path, python: str, env: dict) -> Path:
    db = folder / "small.db"
    shutil.copy(ROOT / "tests" / "fixtures" / "twoterm_rev0003.db", db)
    subprocess.run([python, "-m", "twoterm_cli", "db", "upgrade", "--db", str(db)], env=env, check=True,
                   stdout=subprocess.DEVNULL, cwd=folder)
    return db


def _installed(checkout: Path, folder: Path) -> str:
    """Install ``checkout`` as the README's ``pip install .`` does, in a fresh environment; return its python.

    The package goes into its own folder (a wheel built from the checkout, bytecode compiled by pip); the
    dependencies are this interpreter's, on the path after it. So the editable install's finder, which a
    development environment's every start loads (pathlib and importlib.util, 15 to 40 ms here), is not there.
    """
    site = folder / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(site), str(checkout)], check=True, stdout=subprocess.DEVNULL)
    venv = folder / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    here = next(Path(p) for p in sys.path if p.endswith("site-packages"))
    (next((venv / "lib").glob("python*")) / "site-packages" / "twoterm_bench.pth").write_text(f"{site}\n{here}\n")
    return str(venv / "bin" / "python")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="timed runs per command (after one warm-up)")
    ap.add_argument("--compare", type=Path, metavar="DIR", help="another checkout whose twoterm_cli to time alongside")
    ap.add_argument("--source", action="store_true", help="compile every module from source each run (no cached bytecode)")
    ap.add_argument("--installed", action="store_true",
                    help="time each checkout installed as `pip install .` installs it, not through this environment's "
                         "editable install")
    args = ap.parse_args()
    bytecode = not args.source
    checkouts = {"this": ROOT}
    if args.compare is not None:
        if not (args.compare / "twoterm_cli" / "__init__.py").exists():
            raise SystemExit(f"{args.compare}: no twoterm_cli package there")
        checkouts["compare"] = args.compare.resolve()
    with tempfile.TemporaryDirectory() as tmp:
        # name -> (python, environment): this checkout through the editable install (PYTHONPATH unset),
        # another through PYTHONPATH (ahead of the editable install's finder), or each installed.
        sources = {}
        for name, checkout in checkouts.items():
            (Path(tmp) / name).mkdir()
            if args.installed:
                sources[name] = (_installed(checkout, Path(tmp) / name), _env(None, bytecode))
            else:
                sources[name] = (sys.executable, _env(None if name == "this" else checkout, bytecode))
        dbs = {name: _small_db(Path(tmp) / name, *sources[name]) for name in sources}
        print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs; "
              f"{'cached bytecode' if bytecode else 'compiled from source each run'}; "
              f"{'installed as pip install . does' if args.installed else 'this environment (editable install)'}")
        runs = {(label, name): [] for label, _, _ in COMMANDS for name in sources}
        floor = []
        lines = {(label, name): [sources[name][0], "-m", "twoterm_cli"] + [a.replace("{db}", str(dbs[name])) for a in argv]
                 for label, argv, _ in COMMANDS for name in sources}
        for (label, name), cmd in lines.items():
            _once(cmd, sources[name][1])  # warm-up: file cache and bytecode
        # Round by round, every command once (and the bare interpreter), so a change in the host's own speed
        # (measured here: `python -c pass` from 0.02 to 0.11 s within minutes) falls on every command alike.
        for r in range(args.runs):
            floor.append(_once([sources["this"][0], "-c", "pass"], sources["this"][1]))
            for (label, name), cmd in lines.items():
                runs[label, name].append(_once(cmd, sources[name][1]))
            print(f"\rround {r + 1}/{args.runs}", end="", file=sys.stderr, flush=True)
        print("\r", end="", file=sys.stderr)
        fw = [w for w, _, _ in floor]
        print(f"python -c pass: median {statistics.median(fw):.3f} s, best {min(fw):.3f} s wall "
              f"(the interpreter's own start; a median far above the best says the host's speed varied)")
        head = f"{'command':32} {'wall s':>7} {'best s':>7} {'cpu s':>6} {'RSS MB':>7} {'target':>10}"
        if args.compare:
            head += f" {'compare wall':>12} {'cpu':>5} {'RSS':>5} {'wall ratio':>10}"
        print(head)
        for label, argv, target in COMMANDS:
            med = {n: [statistics.median(r[i] for r in runs[label, n]) for i in range(3)] for n in sources}
            wall, cpu, rss = med["this"]
            best = min(w for w, _, _ in runs[label, "this"])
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
