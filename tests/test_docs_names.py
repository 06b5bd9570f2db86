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


def test_schema_lists_every_predicate_and_fallback():
    schema = (DOCS / "schema.md").read_text()
    assert _backticked(_row(schema, "predicate")) == set(registry.PREDICATES) | {"none"}
    assert _backticked(_row(schema, "fallback")) == set(registry.FALLBACKS)
    occ = [line for line in schema.splitlines() if line.startswith("| predicate |")][1]
    assert _backticked(occ) == set(registry.occupancy_predicates())


def test_filter_doc_has_a_row_per_predicate_class():
    text = (DOCS / "filter.md").read_text()
    for e in registry.PREDICATES.values():
        assert f"`{e.cls.__name__}(" in text, e.cls.__name__


def test_workcell_doc_names_every_payload():
    text = (DOCS / "workcells.md").read_text()
    for name in PAYLOAD_KINDS:
        assert f"`{name}`" in text, name
