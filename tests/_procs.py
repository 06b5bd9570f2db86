"""Helpers for tests that start twoterm processes: their environment, and racers started at one instant."""

import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def child_env() -> dict:
    """The environment of a child process: this folder importable (its helper modules), the rest inherited."""
    return dict(os.environ, PYTHONPATH=str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def race(tmp_path, n, *args):
    """Start n tests/_racer.py processes, let them all go at once, return their stdout lines."""
    go = tmp_path / f"go-{time.monotonic_ns()}"
    procs = [subprocess.Popen([sys.executable, str(HERE / "_racer.py"), args[0], str(args[1]), str(go), *map(str, args[2:])],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env()) for _ in range(n)]
    for p in procs:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()
    go.touch()
    results = [p.communicate(timeout=180) for p in procs]
    for p in procs:
        assert p.returncode == 0, [e for _, e in results]
    return [o.split("\n") for o, _ in results]
