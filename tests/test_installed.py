"""An installed twoterm (``pip install .``, not editable) finds its workcells, migrations, protocols and checkpoints.

The package is built and installed into a folder of its own; it runs with
site processing off (``python -S``), so the development environment's
editable finder is not loaded and every file comes from the installed copy.
"""

import json
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_RUN = r"""
import json, sys
sys.path[:0] = json.loads(sys.argv[1])
import twoterm_cli
from twoterm_cli.__main__ import main
sys.argv = ["twoterm", *sys.argv[2:]]
try:
    main()
    code = 0
except SystemExit as exc:
    code = exc.code or 0
sys.stdout.flush()
print("\n@@", json.dumps({"code": code, "package": twoterm_cli.__file__}), file=sys.stderr)
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    target = tmp_path_factory.mktemp("installed") / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-compile",
                        "--target", str(target), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return [str(target), *site.getsitepackages()]


def _twoterm(paths, cwd: Path, *args: str):
    r = subprocess.run([sys.executable, "-S", "-c", _RUN, json.dumps(paths), *args], capture_output=True, text=True,
                       cwd=cwd, timeout=300, env={"PATH": "/usr/bin:/bin", "COLUMNS": "100", "MUJOCO_GL": "egl"})
    head, _, tail = r.stderr.rpartition("\n@@ ")
    got = json.loads(tail)
    return got["code"], r.stdout, head, got["package"]


def test_the_installed_package_finds_its_files(installed, tmp_path):
    code, out, err, package = _twoterm(installed, tmp_path, "workcells")
    assert code == 0 and "frontier_bench" in out and "libero_frontier_bench" in out, out + err
    assert Path(package).is_relative_to(installed[0]), package  # not the checkout
    code, out, err, _ = _twoterm(installed, tmp_path, "workcells", "show", "frontier_bench")
    assert code == 0 and "payload half-extent" in out, out + err
    code, out, err, _ = _twoterm(installed, tmp_path, "db", "upgrade", "--db", str(tmp_path / "x.db"))
    assert code == 0 and (tmp_path / "x.db").stat().st_size > 0, out + err
    code, out, err, _ = _twoterm(installed, tmp_path, "db", "info", "--db", str(tmp_path / "x.db"))
    assert code == 0 and "; current)" in out, out + err  # the migrations the installed copy ships
    code, out, err, _ = _twoterm(installed, tmp_path, "study", "paper", "--dry-run", "--no-estimate", "--db",
                                 str(tmp_path / "x.db"))
    assert code == 0 and "frontier" in out, out + err
    code, out, err, _ = _twoterm(installed, tmp_path, "policy", "show", "bc")
    assert code == 0 and "content_hash" in out and f"{installed[0]}/twoterm_cli/policies/checkpoints/" in out, out + err
