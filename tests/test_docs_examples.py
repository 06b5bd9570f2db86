"""The fast examples in docs/commands.md are the real output of their commands (docs/_examples.py writes them)."""

import difflib
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _examples():
    spec = importlib.util.spec_from_file_location("docs_examples", ROOT / "docs" / "_examples.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_marked_blocks_are_found():
    ex = _examples()
    lines = (ROOT / "docs" / "commands.md").read_text().splitlines()
    kinds = [b.kind for b in ex.blocks(lines)]
    assert kinds.count("fast") >= 8 and "slow" in kinds


def test_fast_examples_match_the_docs():
    ex = _examples()
    old, new = ex.process(ROOT / "docs" / "commands.md", fast_only=True)
    diff = "".join(difflib.unified_diff([x + "\n" for x in old], [x + "\n" for x in new], "docs", "now", n=1))
    assert old == new, "docs/commands.md is out of date; run `python docs/_examples.py --fast`:\n" + diff


def test_setup_and_slow_blocks_run_in_order(tmp_path):
    ex = _examples()
    doc = tmp_path / "doc.md"
    doc.write_text("\n".join([
        "# x", "", "<!-- example: setup slow -->", "```bash", "twoterm workcells init narrow_pair mine.toml  # a comment", "```", "",
        "<!-- example: slow -->", "```console", "$ twoterm workcells init narrow_pair mine.toml", "stale output", "```", "",
        '<!-- example setup="copy tests/fixtures/twoterm_rev0001.db old.db" -->', "```console",
        "$ twoterm db upgrade --db old.db", "$ echo $?", "```", "",
        "```console", "$ twoterm not run: unmarked", "```", ""]))
    old, new = ex.process(doc, fast_only=False)
    text = "\n".join(new)
    assert "error: mine.toml: already exists" in text and "stale output" not in text  # the setup ran first
    assert "sqlite:///old.db: 0001 -> " in text and "\n0\n" in text
    assert "$ twoterm not run: unmarked" in text
    fast_old, fast_new = ex.process(doc, fast_only=True)
    assert "stale output" in "\n".join(fast_new) and "0001 -> " in "\n".join(fast_new)
