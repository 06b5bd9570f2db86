"""docs/library.md cannot rot: every code block in it is Python, and all of them run, in order, in one namespace.

The blocks run in a fresh temporary directory (they create their own
databases there). A block whose first line is ``# requires: NAME`` is
skipped when NAME cannot be imported (DuckDB is optional); every other
block must run.
"""

import importlib.util
import os
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "library.md"
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```\s*$", re.S | re.M)


def _blocks() -> list[tuple[str, str]]:
    return [(m.group(1).strip(), m.group(2)) for m in FENCE.finditer(DOC.read_text())]


def test_every_block_is_python():
    blocks = _blocks()
    assert len(blocks) >= 8, "docs/library.md lost its examples"
    bad = [lang for lang, _ in blocks if lang != "python"]
    assert not bad, f"docs/library.md has non-Python code blocks (they would not be tested): {bad}"


@pytest.mark.slow
def test_library_doc_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    namespace: dict = {"__name__": "library_md"}
    ran = 0
    for i, (_lang, code) in enumerate(_blocks()):
        first = code.splitlines()[0] if code.strip() else ""
        need = re.match(r"#\s*requires:\s*(\S+)", first)
        if need and importlib.util.find_spec(need.group(1)) is None:
            continue
        try:
            exec(compile(code, f"docs/library.md block {i + 1}", "exec"), namespace)
        except Exception as exc:
            raise AssertionError(f"docs/library.md block {i + 1} failed: {type(exc).__name__}: {exc}\n{code}") from exc
        ran += 1
    assert ran >= 8


def test_every_planner_argument_is_shown():
    """docs/library.md passes every argument of the experiment planners by name (the composite's floors_m among them)."""
    import inspect

    from twoterm_cli.running.experiments import commands

    text = DOC.read_text()
    for fn in (commands.frontier, commands.fallback, commands.noise, commands.occupancy):
        params = list(inspect.signature(fn).parameters.values())[1:]  # after settings
        # **legacy (the older alpha=, barrier_iterations=, ... keywords) is not an argument to show: fallback_opts is.
        for name in [p.name for p in params if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]:
            assert f"{name}=" in text, f"docs/library.md never passes {fn.__name__}({name}=...)"
    assert 'experiments.frontier(\n    settings, predicate="composite"' in text and "floors_m=[None," in text
