"""Declared parameters: a predicate's or fallback's dataclass fields, with units, ranges and help.

A field declared with :func:`param` carries everything the rest of twoterm
needs about it, so nothing downstream names a parameter by hand:

- its type (from the annotation: ``float``, ``int``, ``bool``, optionally
  ``| None``), unit, range and one-line help;
- validation with the message (``alpha must be a number in (0, 1], got 2``)
  that the library raises as ValueError and the command line and study
  files show as one line naming the option or key;
- how a value reads in a report label (``alpha 0.25``; a flag's own words,
  ``to boundary``) when it is not the default, so two arms that differ in it
  never share a label;
- an ``alias``: the older command-line option (``--alias-with-hyphens``)
  and study-file key that set it, kept working for scripts;
- for a predicate, the ``arm`` field of :class:`~twoterm_cli.arms.ArmConfig`
  that carries it (``margin_m``, ``floor_m``).

:class:`Declared` is the base of every predicate and fallback: it validates
(and coerces: an integer given for a float is stored as a float, so the
stored identity does not depend on how it was written) every declared field
after construction, then calls :meth:`Declared.check` for checks across
fields, and gives ``params()``: the name and every parameter, defaults
included, as plain data (what an arm stores and hashes).
"""

from __future__ import annotations

import functools
import math
import typing
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

_META = "twoterm_param"
_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


@dataclass(frozen=True)
class Param:
    """One declared parameter of a predicate or fallback."""

    name: str
    kind: type  # float, int or bool
    default: Any
    optional: bool = False  # None is a value ("none" on the command line)
    unit: str = ""  # metres, ... ('' for a pure number)
    help: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # the lower bound itself is excluded
    high_open: bool = False
    alias: str = ""  # the older option (--alias) and study key (alias) that set it
    arm: str = ""  # predicates: the ArmConfig field that carries it
    label: str = ""  # a flag's words in a label when set ("to boundary"); else "name value"
    headline: bool = False  # shown in a fallback-table label even at its default

    def what(self) -> str:
        """Return what a valid value is, in words ("a number in (0, 1]", "an integer in 1..20")."""
        if self.kind is bool:
            return "true or false"
        noun = "an integer" if self.kind is int else "a number"
        lo, hi = self.low, self.high
        if self.kind is int and lo is not None and hi is not None and not (self.low_open or self.high_open):
            rng = f" in {lo:g}..{hi:g}"
        elif lo is not None and hi is not None:
            rng = f" in {'(' if self.low_open else '['}{lo:g}, {hi:g}{')' if self.high_open else ']'}"
        elif lo is not None:
            rng = f" {'>' if self.low_open else '>='} {lo:g}"
        elif hi is not None:
            rng = f" {'<' if self.high_open else '<='} {hi:g}"
        else:
            rng = ""
        unit = f" ({self.unit})" if self.unit else ""
        return f"{noun}{rng}{unit}" + (" or none" if self.optional else "")

    def _bad(self, value: Any) -> ValueError:
        return ValueError(f"{self.name} must be {self.what()}, got {value!r}")

    def check(self, value: Any) -> Any:
        """Return ``value`` as this parameter's type, or raise ValueError naming the parameter and the range."""
        if value is None:
            if self.optional:
                return None
            raise self._bad(value)
        if self.kind is bool:
            if isinstance(value, (bool, np.bool_)):
                return bool(value)
            raise self._bad(value)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise self._bad(value)
        if self.kind is int:
            if not isinstance(value, (int, np.integer)):
                raise self._bad(value)
            v: Any = int(value)
        else:
            v = float(value)
            if not math.isfinite(v):
                raise self._bad(value)
        if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
            raise self._bad(value)
        if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
            raise self._bad(value)
        return v

    def parse(self, text: str) -> Any:
        """Return the value of command-line text (``0.25``, ``3``, ``true``, ``none``), checked."""
        t = str(text).strip()
        if self.optional and t.lower() == "none":
            return None
        if self.kind is bool:
            if t.lower() in _TRUE:
                return True
            if t.lower() in _FALSE:
                return False
            raise self._bad(t)
        try:
            return self.check(int(t) if self.kind is int else float(t))
        except ValueError:
            raise self._bad(t) from None

    def shown(self, value: Any) -> str:
        """Return how a (non-default) value reads in a label: "alpha 0.25", or a flag's words."""
        if self.kind is bool:
            words = self.label or self.name.replace("_", " ")
            return words if value else f"no {words}"
        if value is None:
            return f"{self.name} none"
        # 12 significant digits: two arms whose values differ beyond :g's six must not share a label.
        return f"{self.name} {value:.12g}"

    def describe(self) -> str:
        """Return the help line: help, valid values and default."""
        if self.default is MISSING:
            default = "required"
        else:
            default = "none" if self.default is None else str(self.default).lower() if self.kind is bool else f"{self.default:g}"
        return f"{self.help}{'; ' if self.help else ''}{self.what()}, default {default}"


def param(default: Any = MISSING, **meta) -> Any:
    """Declare a dataclass field as a parameter: ``alpha: float = param(0.5, low=0, low_open=True, high=1, help=...)``.

    ``meta`` takes :class:`Param`'s fields after ``default``: unit, help,
    low, high, low_open, high_open, alias, arm, label, headline.
    """
    bad = set(meta) - {f.name for f in fields(Param)} | ({"name", "kind", "default", "optional"} & set(meta))
    if bad:
        raise TypeError(f"param() got unknown keyword {sorted(bad)[0]!r}")
    return field(default=default, metadata={_META: meta})


def _kind(hint: Any) -> tuple[type, bool]:
    args = typing.get_args(hint)
    if args and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0], True
    return hint, False


@functools.lru_cache(maxsize=None)
def parameters(cls: type) -> tuple[Param, ...]:
    """Return the declared parameters of a predicate or fallback class, in field order.

    Every init field is a parameter; one written without :func:`param` gets
    its type and default and no range.
    """
    hints = typing.get_type_hints(cls)
    out = []
    for f in fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        kind, optional = _kind(hints[f.name])
        default = f.default if f.default is not MISSING else MISSING
        out.append(Param(f.name, kind, default, optional, **f.metadata.get(_META, {})))
    return tuple(out)


class Declared:
    """Base of predicates and fallbacks: declared fields validated on construction, ``params()`` as plain data."""

    name: ClassVar[str]

    def __post_init__(self) -> None:
        for p in parameters(type(self)):
            object.__setattr__(self, p.name, p.check(getattr(self, p.name)))
        self.check()

    def check(self) -> None:
        """Check what depends on more than one parameter; raise ValueError naming them. Nothing by default."""

    def params(self) -> dict:
        """Return the name and every parameter (defaults included) as plain data (for storage and hashing)."""
        return {"name": self.name, **asdict(self)}  # type: ignore[call-overload]
