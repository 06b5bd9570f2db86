"""A report folder is the previous report or the new one, never a mix; one database gives the same bytes (issue 28, item 5)."""

import hashlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from twoterm_cli.cli import app

from _procs import child_env
from test_failure_paths import _db


def _tree(d: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def _report(db, out):
    r = CliRunner().invoke(app, ["report", "--db", str(db), "--out", str(out)])
    assert r.exit_code == 0, (r.output, r.exception)


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    return _db(tmp_path_factory.mktemp("atomic") / "r.db", episodes=8, steps=60)


def test_two_reports_of_one_database_are_byte_identical(tmp_path, db):
    _report(db, tmp_path / "a")
    time.sleep(1.1)  # a date stamped to the second would now differ
    _report(db, tmp_path / "b")
    a, b = _tree(tmp_path / "a"), _tree(tmp_path / "b")
    assert {n.rsplit(".", 1)[1] for n in a} >= {"html", "md", "csv", "tex", "png", "pdf"}
    assert a == b
    # Rewriting into the same folder gives the same bytes again, and leaves no staged sibling behind.
    _report(db, tmp_path / "a")
    assert _tree(tmp_path / "a") == a
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


def test_a_folder_with_other_files_is_written_in_place_and_keeps_them(tmp_path, db):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "sub").mkdir()
    _report(db, out)
    assert (out / "notes.txt").read_text() == "mine" and (out / "sub").is_dir() and (out / "index.html").exists()
    # A folder of only Markdown and PDF files that no report wrote (no marker) is not replaced either.
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "README.md").write_text("mine")
    (docs / "paper.pdf").write_bytes(b"%PDF mine")
    _report(db, docs)
    assert (docs / "README.md").read_text() == "mine" and (docs / "paper.pdf").read_bytes() == b"%PDF mine"


def _staged(parent: Path, name: str):
    return [p for p in parent.iterdir() if p.name.startswith(f".{name}.new-")]


@pytest.mark.parametrize("files_before_kill", [1, 6])
def test_a_report_killed_part_way_leaves_the_previous_one_intact(tmp_path, files_before_kill):
    old_db = _db(tmp_path / "old.db", episodes=4, steps=40)
    new_db = _db(tmp_path / "new.db", episodes=30, steps=300)  # another report: other tables and figures
    out = tmp_path / "rep"
    _report(old_db, out)
    before = _tree(out)
    p = subprocess.Popen([sys.executable, "-m", "twoterm_cli", "report", "--db", str(new_db), "--out", str(out)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=child_env())
    killed = False
    t0 = time.time()
    while time.time() - t0 < 240 and p.poll() is None:
        staged = _staged(tmp_path, "rep")
        if staged and len(list(staged[0].iterdir())) >= files_before_kill:
            p.send_signal(signal.SIGKILL)
            killed = True
            break
        time.sleep(0.02)
    p.wait(timeout=60)
    assert killed, "the report finished before it could be killed"
    assert _tree(out) == before  # the previous report, every byte, nothing of the new one
    # The next report replaces it whole and clears the killed one's staged folder.
    _report(new_db, out)
    assert _tree(out) != before and not _staged(tmp_path, "rep")
    assert "index.html" in _tree(out)
