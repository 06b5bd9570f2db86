"""One colour and marker per predicate and per fallback, the same in every figure of every report.

Keyed by the registry's stored names (twoterm_cli/filter/registry.py), so a
reader who learned that the composite is a green square on one page finds it
so on the next, whatever else the database holds. The colours are the
Okabe-Ito palette (distinguishable under the common colour-vision
deficiencies); the unfiltered arm is always a black star. A kind registered
later without an entry here gets a grey from a fixed list by name, still
stable from report to report.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Style:
    """How one series is drawn."""

    color: str
    marker: str
    linestyle: str = "-"


UNFILTERED = Style("black", "*", "none")

PREDICATE_STYLES: dict[str, Style] = {
    "conjunctive": Style("#0072B2", "o"),  # blue circle
    "two_site": Style("#D55E00", "s"),  # vermillion square
    "composite": Style("#009E73", "D"),  # green diamond
    "single_terminal": Style("#CC79A7", "v"),  # purple triangle down
    "midpoint": Style("#E69F00", "^"),  # orange triangle up
    "gap_box": Style("#56B4E9", "P"),  # sky-blue plus
    "contact": Style("#8B4513", "X"),  # brown cross
}

FALLBACK_STYLES: dict[str, Style] = {
    "retreat": Style("#0072B2", "o", "-"),
    "hold": Style("#D55E00", "s", "--"),
    "barrier_projection": Style("#009E73", "D", "-."),
    "sampled_search": Style("#CC79A7", "^", ":"),
}

_SPARE = [Style("#555555", "h"), Style("#888888", "p"), Style("#333333", "<"), Style("#777777", ">")]


def _spare(name: str) -> Style:
    return _SPARE[zlib.crc32(name.encode()) % len(_SPARE)]


def predicate_style(name: str | None) -> Style:
    """Return the style of a stored predicate name ('none' or None: the unfiltered black star)."""
    if name in (None, "none"):
        return UNFILTERED
    return PREDICATE_STYLES.get(name) or _spare(name)


def fallback_style(name: str | None) -> Style:
    """Return the style of a stored fallback name (None: the unfiltered black star)."""
    if name is None:
        return UNFILTERED
    return FALLBACK_STYLES.get(name) or _spare(name)
