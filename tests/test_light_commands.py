"""The light commands answer at once: they import no heavy library (docs/architecture.md, "Light commands").

Each check runs the commands through ``twoterm_cli.cli.main`` in a fresh
interpreter and reads ``sys.modules`` afterwards; timings are for
benchmarks/light_commands.py, not for a test.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import typer.main

from twoterm_cli.cli import app

#: Libraries that cost tenths of a second to seconds to import, or hundreds of MB.
HEAVY = ("scipy", "statsmodels", "pandas", "matplotlib", "robosuite", "mujoco", "torch", "numba", "ray")
DATABASE = ("sqlalchemy", "alembic")

_RUN = r"""
import json, sys
from twoterm_cli.cli import main

report, runs = sys.argv[1], json.loads(sys.argv[2])
codes = []
for args in runs:
    sys.argv = ["twoterm", *args]
    try:
        main()
        codes.append(0)
    except SystemExit as exc:
        codes.append(exc.code or 0)
with open(report, "w") as f:
    json.dump({"codes": codes, "modules": sorted({m.split(".")[0] for m in sys.modules})}, f)
"""


def _run(tmp_path: Path, runs: list[list[str]], cwd: Path | None = None) -> tuple[set[str], str]:
    """Run each command line in one fresh interpreter; return the top-level packages it imported and its output."""
    report = tmp_path / "modules.json"
    r = subprocess.run([sys.executable, "-c", _RUN, str(report), json.dumps(runs)], capture_output=True, text=True,
                       cwd=cwd or tmp_path, env={**__import__("os").environ, "COLUMNS": "100"}, timeout=300)
    assert r.returncode == 0 and report.exists(), r.stdout + r.stderr
    got = json.loads(report.read_text())
    assert got["codes"] == [0] * len(runs), (runs, got["codes"], r.stdout[-2000:], r.stderr[-2000:])
    return set(got["modules"]), r.stdout


def _command_paths() -> list[list[str]]:
    out = []

    def walk(cmd, path):
        out.append(path)
        for name, sub in sorted(getattr(cmd, "commands", {}).items()):
            walk(sub, path + [name])

    walk(typer.main.get_command(app), [])
    return out


def test_version_and_every_help_import_no_heavy_or_database_library(tmp_path):
    paths = _command_paths()
    assert ["frontier"] in paths and ["workcells", "show"] in paths
    runs = [["--version"]] + [p + ["--help"] for p in paths]
    loaded, out = _run(tmp_path, runs)
    assert "twoterm 0.1.0" in out and "frontier" in out
    assert not loaded & set(HEAVY + DATABASE), sorted(loaded & set(HEAVY + DATABASE))


def test_workcells_list_show_and_init_import_no_heavy_library(tmp_path):
    # One workcell per payload kind whose half-extent is computed from its dimensions.
    names = ["frontier_bench", "reach_can_72_119", "reach_bar_50_196", "reach_bowl_50_196_beside"]
    loaded, out = _run(tmp_path, [["workcells"]] + [["workcells", "show", n] for n in names]
                       + [["workcells", "show", "frontier_bench", "--json"], ["workcells", "init", "frontier_bench", "mine.toml"]])
    assert (tmp_path / "mine.toml").exists()
    assert "payload half-extent w" in out and '"payload_half_extent_mm":[18.0,34.1]' in "".join(out.split())
    assert not loaded & set(HEAVY + DATABASE), sorted(loaded & set(HEAVY + DATABASE))


def test_sql_on_a_sqlite_file_imports_no_heavy_or_database_library(tmp_path):
    db = tmp_path / "small.db"
    shutil.copy(Path(__file__).parent / "fixtures" / "twoterm_rev0003.db", db)
    loaded, out = _run(tmp_path, [["sql", "--db", str(db), "SELECT count(*) AS n FROM steps"],
                                  ["sql", "--db", str(db), "--format", "tsv", "SELECT seed, success FROM episodes"]])
    assert "n\n20\n" in out and "seed\tsuccess\n" in out
    assert not loaded & set(HEAVY + DATABASE), sorted(loaded & set(HEAVY + DATABASE))
    # JSON reads the boolean columns from the ORM models: SQLAlchemy, still no Alembic.
    loaded, out = _run(tmp_path, [["sql", "--db", str(db), "--format", "json", "SELECT success FROM episodes"]])
    assert '"success": true' in out
    assert not loaded & set(HEAVY + ("alembic",)), sorted(loaded & set(HEAVY + ("alembic",)))


def test_power_imports_only_scipy(tmp_path):
    loaded, out = _run(tmp_path, [["power", "--p-discordant", "0.2", "--difference", "0.1"]])
    assert "matched episodes" in out
    others = set(HEAVY + DATABASE) - {"scipy"}
    assert not loaded & others, sorted(loaded & others)


@pytest.mark.parametrize("name", ["frontier_bench", "reach_can_72_119", "reach_bar_50_196", "reach_bowl_50_196_beside"])
def test_payload_half_extents_from_dimensions_equal_the_built_models(name):
    # workcells show computes these without a simulator; the built model's collision geoms are the reference.
    import numpy as np

    from twoterm_cli.workcells.derived import payload_half_extents
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.spec import load

    spec = load(name)
    wc = Workcell(spec)
    try:
        wc.reset(0, np.random.default_rng(0))
        built = wc.payload_half_extents()
    finally:
        wc.close()
    assert payload_half_extents(spec) == pytest.approx(built, abs=1e-9)


def test_mesh_payloads_have_no_half_extent_without_the_model():
    from twoterm_cli.workcells.derived import payload_half_extents
    from twoterm_cli.workcells.spec import load

    assert payload_half_extents(load("carried_bread")) is None
