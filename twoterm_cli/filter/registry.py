"""The registry of predicates and fallbacks: one entry per kind, declared beside its class.

An entry holds the stored name (the database's), the names the command line
also accepts, the display label for tables and figures, the one-line help,
whether the occupancy experiment evaluates it, and the class that builds it;
the class's declared fields (:mod:`.params`) are its parameters. Help text,
validation, command-line and study-file parameter values, labels, CSV
columns and the occupancy order all read from here, so a new predicate or
fallback is one class with its ``@register_*`` decorator (see
docs/architecture.md, "Where a new thing goes").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterable

from ..errors import InputError, UnknownName, suggest
from .params import Param, parameters


@dataclass(frozen=True)
class PredicateEntry:
    """What twoterm knows about one predicate kind; its parameters are its class's declared fields."""

    name: str  # stored name (arms.predicate)
    label: str  # display label
    cls: type
    aliases: tuple[str, ...] = ()
    help: str = ""
    occupancy: bool = False  # evaluated offline by the occupancy experiment, in registry order

    @property
    def params(self) -> tuple[Param, ...]:
        """Return the declared parameters (:func:`~twoterm_cli.filter.params.parameters`)."""
        return parameters(self.cls)

    def _carries(self, arm_field: str) -> bool:
        return any(p.arm == arm_field for p in self.params)

    @property
    def takes_margin(self) -> bool:
        """Return whether a parameter is the arm's margin (``arm="margin_m"``); False for the contact monitor."""
        return self._carries("margin_m")

    @property
    def takes_floor(self) -> bool:
        """Return whether a parameter is the arm's floor (``arm="floor_m"``; the composite's phi)."""
        return self._carries("floor_m")

    def make(self, margin_m: float | None = None, floor_m: float | None = None):
        """Return the predicate with each parameter declared ``arm=...`` set from that arm field; defaults for the rest."""
        given = {"margin_m": margin_m, "floor_m": floor_m}
        return self.cls(**{p.name: given[p.arm] for p in self.params if p.arm in given})


@dataclass(frozen=True)
class FallbackEntry:
    """What twoterm knows about one fallback kind; its parameters are its class's declared fields."""

    name: str
    label: str
    cls: type
    aliases: tuple[str, ...] = ()
    help: str = ""

    @property
    def params(self) -> tuple[Param, ...]:
        """Return the declared parameters (:func:`~twoterm_cli.filter.params.parameters`)."""
        return parameters(self.cls)

    def parameters(self) -> tuple[str, ...]:
        """Return the names of the fallback's parameters (its dataclass fields)."""
        return tuple(p.name for p in self.params)

    def make(self, **params):
        """Return the fallback with these parameters (defaults for the rest); raise InputError for unknown ones."""
        bad = set(params) - set(self.parameters())
        if bad:
            raise UnknownName(f"fallback {self.name} has no parameter {sorted(bad)[0]!r}; it takes {', '.join(self.parameters()) or 'none'}")
        return self.cls(**params)

    def stored(self, fallback_params: dict, extra: dict | None = None) -> dict:
        """Return the parameters an arm stored: ``fallback_params``, and any older arm kept in ``extra``.

        Arms stored before the parameters were resolved kept the ones they
        set (sampled search's to_boundary, barrier projection's alpha) in
        ``extra``, under the parameter's own name.
        """
        old = {p.name: extra[p.name] for p in self.params if extra and p.name in extra and p.name not in fallback_params}
        return {**old, **fallback_params}

    def label_for(self, params: dict, headline: bool = False) -> str:
        """Return the label with every parameter that differs from its default: "barrier projection (alpha 0.25)".

        ``headline``: parameters declared ``headline=True`` are shown even at
        their default (the fallback table always says barrier projection's alpha).
        """
        shown = [p.shown(params[p.name]) for p in self.params
                 if p.name in params and (params[p.name] != p.default or (headline and p.headline))]
        return self.label + (f" ({', '.join(shown)})" if shown else "")


PREDICATES: dict[str, PredicateEntry] = {}
FALLBACKS: dict[str, FallbackEntry] = {}


def _cli_name(name: str) -> str:
    return name.replace("_", "-")


def register_predicate(label: str, aliases: tuple[str, ...] = (), help: str = "",
                       occupancy: bool = False) -> Callable[[type], type]:
    """Class decorator: register a Predicate subclass under its ``name`` (its parameters: its declared fields)."""

    def deco(cls: type) -> type:
        PREDICATES[cls.name] = PredicateEntry(cls.name, label, cls, tuple(aliases), help, occupancy)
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


# -- fallback parameters given by name (command line, study files, library) ----------------------------


@dataclass(frozen=True)
class Given:
    """One fallback parameter value as a user gave it.

    ``key`` is a parameter name (``alpha``: every listed fallback that has
    it) or ``FALLBACK.NAME`` (``barrier.alpha``); ``where`` is how an error
    names it (``--fallback-param alpha``, ``--alpha``, a study file's
    ``fallback_params.alpha``); ``text``: the value is command-line text, to
    be parsed by the parameter's type.
    """

    where: str
    key: str
    value: Any
    text: bool = False


def aliases() -> dict[str, tuple[str, Param]]:
    """Return {alias: (fallback, parameter)} for every parameter declared with an older option name."""
    return {p.alias: (e.name, p) for e in FALLBACKS.values() for p in e.params if p.alias}


def fallback_param_names() -> tuple[str, ...]:
    """Return the parameter names of every registered fallback, in registry order, each once."""
    return tuple(dict.fromkeys(p.name for e in FALLBACKS.values() for p in e.params))


def given(values: dict | Iterable[Given] | None, where: str = "") -> list[Given]:
    """Return ``values`` as :class:`Given`: a dict {key: value} (nested {fallback: {name: value}} too) or Given items."""
    if values is None:
        return []
    if not isinstance(values, dict):
        return list(values)
    out = []
    for k, v in values.items():
        if isinstance(v, dict):
            out += [Given(f"{where}{k}.{k2}", f"{k}.{k2}", v2) for k2, v2 in v.items()]
        else:
            out.append(Given(f"{where}{k}", str(k), v))
    return out


def resolve_params(fallbacks: Iterable[str], values: dict | Iterable[Given] | None) -> dict[str, dict]:
    """Return {fallback: {parameter: value}} for the listed (stored) fallbacks, each value checked.

    Raise InputError naming the option or key: an unknown parameter (with a
    suggestion), a bad value (its range), or a parameter of no listed
    fallback set to other than its default (it would be silently ignored).
    """
    fbs = list(fallbacks)
    out: dict[str, dict] = {f: {} for f in fbs}
    first: dict[tuple[str, str], Given] = {}  # who set each (fallback, parameter) first: two different values are refused
    for g in given(values):
        fb_name, _, pname = g.key.rpartition(".")
        try:
            entries = [fallback(fb_name)] if fb_name else list(FALLBACKS.values())
        except UnknownName as exc:
            raise UnknownName(f"{g.where}: {exc}") from None
        owners = [e for e in entries if pname in e.parameters()]
        if not owners:
            known = sorted({n for e in entries for n in e.parameters()})
            where = f"fallback {entries[0].name} has no" if fb_name else "no fallback has a"
            raise UnknownName(f"{g.where}: {where} parameter {pname!r}{suggest(pname, known)}; "
                              f"parameters: {', '.join(known) or 'none'}")
        for e in owners:
            p = next(q for q in e.params if q.name == pname)
            try:
                v = p.parse(g.value) if g.text else p.check(g.value)
            except ValueError as exc:
                raise InputError(f"{g.where}: {exc}") from None
            if e.name in out:
                if pname in out[e.name] and out[e.name][pname] != v:
                    raise InputError(f"{first[(e.name, pname)].where} and {g.where} both set {e.name}.{pname}, to "
                                     f"{out[e.name][pname]!r} and {v!r}: give one")
                first.setdefault((e.name, pname), g)
                out[e.name][pname] = v
            elif not any(o.name in out for o in owners) and v != p.default:
                names = " or ".join(o.name for o in owners)
                raise InputError(f"{g.where} applies to {names}, which the fallbacks run ({', '.join(fbs) or 'none'}) do not include")
    return out


def params_help() -> str:
    """Return the help text's list of the fallbacks' parameters: "retreat: min_speed; barrier_projection: alpha, ..."."""
    return "; ".join(f"{e.name}: " + ", ".join(p.name for p in e.params) for e in FALLBACKS.values() if e.params)
