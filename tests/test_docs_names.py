"""The names the docs list are the registry's names (docs cannot drift from the code)."""

import re
from pathlib import Path

from twoterm_cli.filter import registry
from twoterm_cli.workcells.payloads import PAYLOAD_KINDS

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _backticked(line: str) -> set[str]:
    return set(re.findall(r"`([a-z_]+)`", line))


def _row(text: str, first_cell: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(f"| {first_cell} |"))


def test_schema_names_only_registered_predicates_and_fallbacks():
    # The docs give examples and point at the registry (`--help` lists every name); a name they give must be a real one,
    # and a new kind needs no docs edit.
    schema = (DOCS / "schema.md").read_text()
    assert _backticked(_row(schema, "predicate")) <= set(registry.PREDICATES) | {"none"}
    assert _backticked(_row(schema, "fallback")) <= set(registry.FALLBACKS)
    occ = [line for line in schema.splitlines() if line.startswith("| predicate |")][1]
    assert _backticked(occ) <= set(registry.occupancy_predicates())


def test_filter_doc_names_only_registered_predicate_classes():
    import twoterm_cli.filter as core

    named = set(re.findall(r"`([A-Z][A-Za-z]+)\(", (DOCS / "filter.md").read_text()))
    assert named and all(hasattr(core, n) for n in named), sorted(n for n in named if not hasattr(core, n))


def test_workcell_doc_names_every_payload():
    text = (DOCS / "workcells.md").read_text()
    for name in PAYLOAD_KINDS:
        assert f"`{name}`" in text, name
