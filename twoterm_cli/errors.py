"""The exceptions twoterm raises on purpose: one base, one subclass per kind of failure.

Everything the library raises deliberately derives from :class:`TwotermError`,
so a caller (the CLI among them) can tell "the input or the environment is
wrong, and the message says how" from a bug, which stays a traceback. The
subclasses keep the built-in base they had before this module existed
(``ValueError`` for bad input, ``RuntimeError`` for a failed simulation), so
code that caught those still works.
"""

from __future__ import annotations


class TwotermError(Exception):
    """An expected failure: the message is one line that says what to change."""


class InputError(TwotermError, ValueError):
    """An option, name or file given to twoterm is invalid (the message names the value)."""


class StoreError(TwotermError):
    """The results database cannot be opened or used as asked."""


class SimulationFailure(TwotermError, RuntimeError):
    """A simulation could not go on (physics became invalid)."""


class PolicyFailure(TwotermError, ValueError):
    """A policy cannot be made, loaded or run as asked."""


class UnknownName(InputError):
    """A name (predicate, fallback, policy, payload, workcell) is not one twoterm knows."""


def suggest(name: str, choices) -> str:
    """Return " (did you mean 'x'?)" for the closest of ``choices`` to ``name``, or ''."""
    import difflib

    near = difflib.get_close_matches(str(name), sorted(choices), n=1)
    return f" (did you mean '{near[0]}'?)" if near else ""
