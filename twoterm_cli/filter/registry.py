"""The registry of predicates and fallbacks: one entry per kind, declared beside its class.

An entry holds the stored name (the database's), the names the command line
also accepts, the display label for tables and figures, the one-line help,
and the class that builds it. Help text, validation, labels and the
occupancy order all read from here, so a new predicate or fallback is one
class with its ``@register_*`` decorator (see docs/filter.md, "Adding a
predicate, fallback or region").
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Callable

from ..errors import UnknownName, suggest


@dataclass(frozen=True)
class PredicateEntry:
    """What twoterm knows about one predicate kind."""

    name: str  # stored name (arms.predicate)
    label: str  # display label
    cls: type
    aliases: tuple[str, ...] = ()
    help: str = ""
    takes_margin: bool = True  # the margin rho (metres); False for the contact monitor
    takes_floor: bool = False  # a per-terminal floor phi (the composite)
    occupancy: bool = False  # evaluated offline by the occupancy experiment, in registry order

    def make(self, margin_m: float | None = None, floor_m: float | None = None):
        """Return the predicate with these parameters."""
        if not self.takes_margin:
            return self.cls()
        if self.takes_floor:
            return self.cls(margin_m, floor_m)
        return self.cls(margin_m)


@dataclass(frozen=True)
class FallbackEntry:
    """What twoterm knows about one fallback kind."""

    name: str
    label: str
    cls: type
    aliases: tuple[str, ...] = ()
    help: str = ""

    def parameters(self) -> tuple[str, ...]:
        """Return the names of the fallback's parameters (its dataclass fields)."""
        return tuple(f.name for f in fields(self.cls))

    def make(self, **params):
        """Return the fallback with these parameters (defaults for the rest); raise InputError for unknown ones."""
        bad = set(params) - set(self.parameters())
        if bad:
            raise UnknownName(f"fallback {self.name} has no parameter {sorted(bad)[0]!r}; it takes {', '.join(self.parameters()) or 'none'}")
        return self.cls(**params)


PREDICATES: dict[str, PredicateEntry] = {}
FALLBACKS: dict[str, FallbackEntry] = {}


def _cli_name(name: str) -> str:
    return name.replace("_", "-")


def register_predicate(label: str, aliases: tuple[str, ...] = (), help: str = "", takes_margin: bool = True,
                       takes_floor: bool = False, occupancy: bool = False) -> Callable[[type], type]:
    """Class decorator: register a Predicate subclass under its ``name``."""

    def deco(cls: type) -> type:
        PREDICATES[cls.name] = PredicateEntry(cls.name, label, cls, tuple(aliases), help, takes_margin, takes_floor, occupancy)
        return cls

    return deco


def register_fallback(label: str, aliases: tuple[str, ...] = (), help: str = "") -> Callable[[type], type]:
    """Class decorator: register a fallback class under its ``name``."""

    def deco(cls: type) -> type:
        FALLBACKS[cls.name] = FallbackEntry(cls.name, label, cls, tuple(aliases), help)
        return cls

    return deco


def _names(entries: dict) -> dict[str, str]:
    # Every accepted spelling, lower case, mapped to the stored name.
    out = {}
    for e in entries.values():
        for n in (e.name, _cli_name(e.name), *e.aliases):
            out[n.lower()] = e.name
    return out


def _lookup(kind: str, name: str, entries: dict):
    table = _names(entries)
    key = str(name).strip().lower()
    if key in table:
        return entries[table[key]]
    shown = ", ".join(cli_choices(entries))
    raise UnknownName(f"unknown {kind} {name!r}{suggest(key, table)}; choose from {shown}")


def predicate(name: str) -> PredicateEntry:
    """Return the entry of a predicate by stored name or alias; raise UnknownName with a suggestion."""
    return _lookup("predicate", name, PREDICATES)


def fallback(name: str) -> FallbackEntry:
    """Return the entry of a fallback by stored name or alias; raise UnknownName with a suggestion."""
    return _lookup("fallback", name, FALLBACKS)


def cli_choices(entries: dict) -> list[str]:
    """Return the names help text shows: the stored names, the ones tables and the database use, in order.

    The command line also accepts each with hyphens and the short aliases.
    """
    return list(entries)


def aliases_help(entries: dict) -> str:
    """Return "conj = conjunctive, ..." for the short aliases help text mentions."""
    return ", ".join(f"{a} = {e.name}" for e in entries.values() for a in e.aliases if a != _cli_name(e.name))


def occupancy_predicates() -> tuple[str, ...]:
    """Return the stored names of the predicates the occupancy experiment evaluates, in table order."""
    return tuple(e.name for e in PREDICATES.values() if e.occupancy)


def label(name: str | None) -> str:
    """Return the display label of a stored predicate or fallback name ('No filter' for 'none')."""
    if name in (None, "none"):
        return "No filter"
    e = PREDICATES.get(name) or FALLBACKS.get(name)
    return e.label if e else str(name)
